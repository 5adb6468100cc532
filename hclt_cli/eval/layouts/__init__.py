"""Readers for benchmark downloads whose folders do not look like OTB or VOT: each module
knows one benchmark's published layout, tells it from its files (``is_*``) and reads it
into :class:`~hclt_cli.eval.annotations.Sequence` objects (``read_*``)."""
