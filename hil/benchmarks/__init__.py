"""Every benchmark in one place: commands that print figures and ratios against a
baseline measured in the same run (the codec and the round trip, ``protocol``; the
embedded bus against UDP, ``local_bus``; where the bridge's own cost goes,
``bridge_cost``; a campaign sample's cost and a cluster against one process,
``campaign_*``), and the round trips they share (``roundtrip``).  Each runs as
``python -m hil.benchmarks.NAME``."""
