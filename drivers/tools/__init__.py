"""Generators that write into ``firmware_model`` from the DBC (``python -m
drivers.tools.gen_facts``, ``python -m drivers.tools.gen_frames``): the firmware imports
nothing of the drivers, so what it needs of the protocol is generated source, checked by
the tests to be up to date."""
