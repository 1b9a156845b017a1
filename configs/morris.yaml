# Morris screening (elementary effects) of ten parameters of the reference pump (+-20 % of the base
# values; +-12 % for the spool spring and preload, +-10 % for the jet and the pilot area, +-8 % for
# the spool diameter, so that every run regulates somewhere on the cycle and the regulated pressure
# is defined in all of them)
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
  spool.spring_rate: {scale_range: [0.88, 1.12]}
  spool.precompression: {scale_range: [0.88, 1.12]}
  spool.diameter: {scale_range: [0.92, 1.08]}
  ring.spring_rate: {scale_range: [0.8, 1.2]}
  ring.precompression: {scale_range: [0.8, 1.2]}
  ring.pilot_area: {scale_range: [0.9, 1.1]}
  orifice.diameter: {scale_range: [0.9, 1.1]}
  valve.hole_diameter: {scale_range: [0.8, 1.2]}
  spool.damping: {scale_range: [0.8, 1.2]}
  ring.damping: {scale_range: [0.8, 1.2]}
design: {name: morris, trajectories: 40, num_levels: 4}
seed: 20132
jobs: -1
solver: fast                 # compiled solver (model/fast.py); tested within 0.5 % pu of the reference
timeout_s: 300
