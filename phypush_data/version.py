"""The toolkit's version, written into every recording and dataset."""
__version__ = "0.1.0"
