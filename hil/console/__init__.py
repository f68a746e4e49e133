"""The bench console (``sma-hil console``): a Textual live view and operator keys over
processes that never wait for it (docs/console.md)."""
