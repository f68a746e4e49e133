"""One TOML file per bench: its schema and loading (``schema``, ``config``), the one
validation pass (``checks``), the packaged benches and families, the registry of laws and
plants with this project's own (``registry``, ``builtin``), and the composition root that
assembles every part from it (``build``, ``assembly``)."""
