# Thesis Figs 3.6-3.10 (Celebi 2013, §3.3): the reference pump on a dyno-like engine speed cycle.
# NOTE: profiles/dyno_like_speed.csv is RECONSTRUCTED from the thesis' description of its
# Fig 3.6 (800-3000 rpm, 600 s); it is NOT measured dynamometer data, and no measured pressure
# trace is given, so no error metrics are computed.
name: dyno
description: Reference pump on the reconstructed (not measured) dyno-like speed cycle (Figs 3.6-3.10)
pump: pumps/reference.yaml
scenario:
  profile: {kind: table, path: profiles/dyno_like_speed.csv}
  output_rate_hz: 10
factors: {}
design: one_at_a_time
seed: 0
jobs: 1
solver: reference
timeout_s: 600
