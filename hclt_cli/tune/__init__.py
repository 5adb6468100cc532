"""``hclt tune``: a search over HCLT's parameters on a set of sequences, run by Ray Tune,
with every trial scored as ``hclt eval`` scores it (``pip install 'hclt[ray]'``)."""
