"""Subcommands of the ``delens`` command line (see :mod:`delens.cli`)."""
