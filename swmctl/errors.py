"""User-facing errors: the CLI prints their message on one line and exits with code 2."""


class SwmctlError(Exception):
    """Bad input or an unusable resource (path, file, argument). The message is shown as-is."""


class NotAvailableYet(SwmctlError):
    """A command or option of the design that is not built yet."""
