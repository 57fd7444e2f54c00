"""The excitation design's defaults, one definition for fivebar_planner.excitation, `fivebar plan
--excitation` and `fivebar robustness --identify` (importable without the design's solvers)."""

PERIOD = 4.0               # s
PERIODS = 3
HARMONICS = 6
MARGIN = 0.2               # |kappa_2|, |kappa_1,i| along the motion
TORQUE_MAX = 8.0           # N m, peak motor torque of the nominal feedforward
SPEED_MAX = 60.0           # rad/s, peak motor speed
EVALUATIONS = 300          # condition-number evaluations of each start's Nelder-Mead
STARTS = 6                 # seeded starts of the design's optimisation, the best of them (design)
