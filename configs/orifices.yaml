# Thesis Figs 3.13-3.14 (Celebi 2013, §3.4): restrictor (jet) diameter and spool opening-hole
# diameter at 0.5, 1 (base), 1.5 and 2 times the base value, one at a time, on the linear
# 0 -> 3000 rpm in 50 s ramp.  1 + 3 + 3 = 7 runs.
name: orifices
description: Sensitivity of gallery pressure to the jet and opening-hole diameters (thesis Figs 3.13-3.14)
pump: pumps/reference.yaml
scenario:
  profile: {kind: ramp, start_rpm: 0, end_rpm: 3000, duration_s: 50}
  output_rate_hz: 10
factors:
  orifice.diameter: {scale: [0.5, 1, 1.5, 2]}
  valve.hole_diameter: {scale: [0.5, 1, 1.5, 2]}
design: one_at_a_time
seed: 0
jobs: 2
solver: reference
timeout_s: 300
