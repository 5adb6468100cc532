"""hclt's version, in a module of its own: the parts that stamp it on what they write (the
MCAP log, a board's calibration, the model store's downloads) read it here, not from the
package root, whose lazy re-export of the library API would make the bottom of the
package depend on its top."""

__version__ = "0.1.0"
