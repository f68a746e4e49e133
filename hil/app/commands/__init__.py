"""One module per ``sma-hil`` command: each has ``add_parser(sub)``, which declares its
options (converted and checked as they are parsed) and registers ``main(args)``, which
checks what the options alone cannot, loads the bench and hands over to the module that
runs the command (imported then: the parser imports nothing heavy).  ``hil.app.cli``
lists them in the order ``sma-hil --help`` shows."""
