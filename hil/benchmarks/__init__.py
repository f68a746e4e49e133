"""Every benchmark in one place: what prints figures and ratios against a baseline
measured in the same run.  Behind the commands ``sma-hil latency`` (``latency``: the
bridge against the bus's and the machine's floors) and ``sma-hil bench-plant``
(``plant``: one plant step); run as ``python -m hil.benchmarks.NAME``: the codec and the
round trip (``protocol``), the embedded bus against UDP (``local_bus``), where the
bridge's own cost goes (``bridge_cost``), a campaign sample's cost and a cluster against
one process (``campaign_*``), the pytest plugin's benches (``plugin``); and the round
trips they share (``roundtrip``)."""
