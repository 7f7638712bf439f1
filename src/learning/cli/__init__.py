"""The ``dexcraft`` command line: thin parsers that call library functions."""
