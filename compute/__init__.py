"""RockSupport compute: the CPU pipeline from a laser scan to joint sets, bolts and assessment."""

__version__ = "0.1.0"
