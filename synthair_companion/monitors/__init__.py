"""Fault monitors (paper Section VI): the pitot against the synthetic airspeed, and the
estimator's own sensors on the filter innovations, with isolation by paper Table 4."""
