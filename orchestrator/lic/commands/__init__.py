"""The sub-commands of ``lic``, one module each with ``register(subparsers)`` (see :mod:`lic.cli`)."""
