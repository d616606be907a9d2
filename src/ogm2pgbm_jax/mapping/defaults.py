"""Defaults of the mapping with known poses (here so that ``--help`` needs nothing else)."""

#: Metres a beam without a return is traced free unless told otherwise (and the cap of a
#: scanner's own maximum range: the Intel log's 81.83 m would trace every no-return beam
#: across the whole building).
DEFAULT_MAX_RANGE = 20.0
#: Occupancy of a beam's end cell / of the cells it passes (log-odds inverse sensor model).
P_HIT = 0.8
P_MISS = 0.45
