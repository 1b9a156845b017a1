# Thesis Figs 3.1-3.5 (Celebi 2013, §3.2): the reference pump on the 700 -> 4000 rpm ramp over
# 600 s; one run (no factors).
name: thesis_ramp
description: Reference pump on the thesis' 700 -> 4000 rpm in 600 s ramp (Figs 3.1-3.5)
pump: pumps/reference.yaml
scenario:
  profile: {kind: ramp, start_rpm: 700, end_rpm: 4000, duration_s: 600}
  output_rate_hz: 10
factors: {}
design: one_at_a_time
seed: 0
jobs: 1
solver: reference
timeout_s: 600
