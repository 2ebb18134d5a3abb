"""The start-state seeds of the learning studies: choose on one range, report on another.

A setting (a hyper-parameter, a checkpoint, an observation option) chosen because it looked
best on some seeds looks better on those seeds than it is. So every figure the docs report
for a learned policy comes from :data:`TEST_SEEDS`, which no choice was ever made on, and
every choice is made on :data:`SELECTION_SEEDS`; ``mlccst eval`` uses the test seeds by
default. Training episodes start from the generators of seeds ``seed + k`` (copy k) and the
states they continue into, never from a generator made with one of these seeds.
"""

from __future__ import annotations

__all__ = ["SELECTION_SEEDS", "TEST_SEEDS"]

#: seeds to choose settings and checkpoints on (benchmarks/training_study.py)
SELECTION_SEEDS = tuple(range(1000, 1020))
#: seeds to report on; nothing is ever chosen on them
TEST_SEEDS = tuple(range(2000, 2040))

