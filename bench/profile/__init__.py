"""Profiles: where one step's time goes, piece by piece, timed where the library calls its pieces
(bench.common.timing.Clock)."""
