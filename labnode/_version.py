"""The labnode version, in its own module so that it imports even when an editable install
recorded ``labnode`` as a namespace package (it was installed before ``__init__.py`` existed)."""

__version__ = "0.1.0"
