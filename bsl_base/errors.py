"""Error root for bsl-workbench."""


class BslError(Exception):
    """Root of all errors bsl reports as one line and exit code 1."""
