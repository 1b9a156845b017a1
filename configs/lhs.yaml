# Latin hypercube over six control-side parameters of the reference pump (ranges about +-30 %
# of the base values), 256 runs on the 0 -> 3000 rpm in 50 s ramp; reproducible from the seed.
name: lhs
description: Latin hypercube of spool, ring, jet and hole parameters on the 0 -> 3000 rpm ramp
pump: pumps/reference.yaml
scenario:
  profile: {kind: ramp, start_rpm: 0, end_rpm: 3000, duration_s: 50}
  output_rate_hz: 10
factors:
  spool.spring_rate: {scale_range: [0.7, 1.3]}
  spool.precompression: {scale_range: [0.7, 1.3]}
  ring.spring_rate: {scale_range: [0.7, 1.3]}
  ring.precompression: {scale_range: [0.7, 1.3]}
  orifice.diameter: {scale_range: [0.7, 1.3]}
  valve.hole_diameter: {scale_range: [0.7, 1.3]}
design: {name: latin_hypercube, samples: 256}
seed: 20130601
jobs: -1
solver: fast                 # compiled solver (model/fast.py); tested within 0.5 % pu of the reference
timeout_s: 300
