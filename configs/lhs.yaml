# Latin hypercube over six control-side parameters of the reference pump (ranges about +-30 %
# of the base values), 256 runs on the 0 -> 3000 rpm in 50 s ramp; reproducible from the seed.
name: lhs
description: Latin hypercube of spool, ring, jet and hole parameters on the 0 -> 3000 rpm ramp
pump: pumps/reference.yaml
scenario:
  profile: {kind: ramp, start_rpm: 0, end_rpm: 3000, duration_s: 50}
  output_rate_hz: 10
factors:
  spool.spring_rate: {range: [2800.0, 5200.0]}        # base 4000 N/m
  spool.precompression: {range: [6.0e-3, 11.0e-3]}    # base 8.475e-3 m
  ring.spring_rate: {range: [1.4e4, 2.6e4]}           # base 2.0e4 N/m
  ring.precompression: {range: [1.4e-3, 2.6e-3]}      # base 2.0e-3 m
  orifice.diameter: {range: [0.85e-3, 1.55e-3]}       # base 1.2e-3 m
  valve.hole_diameter: {range: [1.05e-3, 1.95e-3]}    # base 1.5e-3 m
design: {name: latin_hypercube, samples: 256}
seed: 20130601
jobs: -1
solver: fast                 # compiled solver (model/fast.py); tested within 0.5 % pu of the reference
timeout_s: 300
