"""sma-hil's pytest plugin (``hil.testing.plugin``, entry point ``pytest11``): the
``sma_bench`` fixtures, a bench in real time (``realtime``) or on simulated time
(``lockstep``), its monitor (``signals``), figures and failure reports.  docs/testing.md
describes the surface.  Nothing is imported here: pytest loads the plugin in every
session, and a bench's modules load only when a fixture is used.
"""
