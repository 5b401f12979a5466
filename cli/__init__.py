"""The ``sdfprep`` command line (thin: parse, log, call the library, map errors to exit codes)."""
