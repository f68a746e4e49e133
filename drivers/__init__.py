"""The ground floor with I/O: the rig's protocol (``drivers.protocol``), the transports it
travels on (``drivers.transports``), the generators that write what the firmware needs of
the protocol into ``firmware_model`` (``drivers.tools``), and, at the root, the DBC
(``sma_rig.dbc``) and the project's exception tree (``drivers.errors``).  Nothing here
imports ``hil``."""
