"""What a run decides and leaves behind, for every command alike: its verdict
(``verdict``: checks, the root fault, the exit status), what a person reads (``summary``,
``report``: the verdict first, then the files), the output files, checked before any
work and written whole (``outputs``), figures (``plot``) and frame traces (``trace``)."""
