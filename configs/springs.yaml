# Thesis Figs 3.11-3.12 (Celebi 2013, §3.4): spool (valve) spring rate and control-ring spring
# rate at 0.5, 1 (base), 1.5 and 2 times the base value, one at a time, on the linear
# 0 -> 3000 rpm in 50 s ramp.  1 + 3 + 3 = 7 runs.
name: springs
description: Sensitivity of gallery pressure to the spool and ring spring rates (thesis Figs 3.11-3.12)
pump: pumps/reference.yaml
scenario:
  profile: {kind: ramp, start_rpm: 0, end_rpm: 3000, duration_s: 50}
  output_rate_hz: 10
factors:
  spool.spring_rate: {scale: [0.5, 1, 1.5, 2]}
  ring.spring_rate: {scale: [0.5, 1, 1.5, 2]}
design: one_at_a_time
seed: 0
jobs: 2
solver: reference
timeout_s: 300
