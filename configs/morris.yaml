# Morris screening (elementary effects) of ten parameters of the reference pump (+-20 % of the base
# values; +-12 % for the spool spring and preload, +-8 % for the spool diameter, so that every run regulates somewhere on the cycle and the
# regulated pressure is defined in all of them)
# on the reconstructed dyno-like speed cycle (600 s; NOT measured data, see dyno.yaml):
# which parameters matter at all, and which act through interactions or non-linearly (sigma).
# (k + 1) x trajectories = 11 x 40 = 440 runs, well under a minute on 2 cores.
# Then:  vdop-doe analyze results/morris   (mu, mu*, sigma with bootstrap CIs, convergence,
#        mu* of gallery pressure, eccentricity and valve opening over the cycle in sensitivity.rrd)
name: morris
description: Morris screening of spool, ring, jet, hole and damping parameters on the dyno-like cycle
pump: pumps/reference.yaml
scenario:
  profile: {kind: table, path: profiles/dyno_like_speed.csv}
  output_rate_hz: 10
factors:
  spool.spring_rate: {range: [3520.0, 4480.0]}        # base 4000 N/m (+-12 %)
  spool.precompression: {range: [7.46e-3, 9.49e-3]}   # base 8.475e-3 m (+-12 %)
  spool.diameter: {range: [0.0110, 0.0130]}           # base 12 mm (+-8 %: the force goes with d^2)
  ring.spring_rate: {range: [1.6e4, 2.4e4]}           # base 2.0e4 N/m
  ring.precompression: {range: [1.6e-3, 2.4e-3]}      # base 2.0e-3 m
  ring.pilot_area: {range: [4.8e-4, 7.2e-4]}          # base 6.0e-4 m2
  orifice.diameter: {range: [0.96e-3, 1.44e-3]}       # base 1.2e-3 m
  valve.hole_diameter: {range: [1.2e-3, 1.8e-3]}      # base 1.5e-3 m
  spool.damping: {range: [24.0, 36.0]}                # base 30 N s/m (effective damping)
  ring.damping: {range: [2960.0, 4440.0]}             # base 3700 N s/m
design: {name: morris, trajectories: 40, num_levels: 4}
seed: 20132
jobs: -1
solver: fast                 # compiled solver (model/fast.py); tested within 0.5 % pu of the reference
timeout_s: 300
