"""The command line, the top floor: it parses (``cli``, ``options``, one module per
command in ``commands``), wires what the command runs from the parts the composition
root assembles (``hil.bench.assembly``) and the session runner (``hil.runtime.session``),
and prints what ``hil.outcome`` decided.  Nothing below imports it."""
