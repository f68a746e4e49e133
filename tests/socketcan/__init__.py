"""Tests that need a kernel with SocketCAN and ``vcan0``: run inside the VM (docs/socketcan.md).

A package, so that its ``conftest.py`` does not replace ``tests/conftest.py`` as the
module ``conftest`` that the other tests import helpers from.
"""
