"""The links a frame travels on, each a python-can backend, so a node never knows which
it is on: ``bus`` (a bench's ``[bus]`` table, opened; sends and receives with timeouts),
``local_bus`` (``sma_local``: the project's embedded bus on Unix sockets, with
``local_dir`` and ``local_wire``), ``serial_bus`` (``sma_serial``: COBS + CRC-16 framing,
``cobs``), ``udp_loopback`` (``sma_udp_loopback``), and two tools on any of them: an echo
peer (``echo``) and a check that UDP frames stay on the host (``udp_leak_check``)."""
