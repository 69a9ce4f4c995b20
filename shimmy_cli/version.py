"""The release of shimmy: one place, which the package, its metadata and its tables read."""

__version__ = "0.2.0"
