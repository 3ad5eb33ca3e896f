"""Sample surveys with ground truth and their generators (see README.md)."""

import extension_package  # noqa: F401  (the library as thermal_twin.thermal_addon, one copy per process)
