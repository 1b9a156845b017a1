# The thesis' own results (Celebi 2013, chapter 3) as calibration targets for the reference pump.
# The thesis publishes no dimensional values for the spool, ring and restrictor (its chapter 2
# gives the equations, 7 vanes, 5W-30 at 110 C and C_d = 0.611; its results are in pu), so the
# parameters fitted here are reconstructed ones; see docs/model.md, "Calibration to the thesis".
#   vdop-doe calibrate configs/calibration/thesis.yaml --write-pump configs/pumps/reference.yaml
name: thesis
description: Reference pump fitted to the thesis' base case (Figs 3.2-3.5, 3.9) and its ring-spring and jet statements (Figs 3.12-3.13)
pump: ../pumps/reference.yaml
solver: fast
jobs: 1
seed: 0
timeout_s: 60
scenarios:
  thesis_ramp: {profile: {kind: ramp, start_rpm: 700, end_rpm: 4000, duration_s: 600}, output_rate_hz: 10}
  static: {profile: {kind: steady, speeds_rpm: [2500, 3000, 3300]}}
parameters:
  spool.precompression: {bounds: [1.0e-4, 2.0e-2], scale: log}
  spool.spring_rate: {bounds: [2.0e3, 3.0e5], scale: log}
  ring.precompression: {bounds: [3.0e-4, 1.0e-2], scale: log}
  ring.spring_rate: {bounds: [5.0e3, 1.0e5], scale: log}
  valve.hole_diameter: {bounds: [7.0e-4, 4.0e-3], scale: log}
  orifice.diameter: {bounds: [6.0e-4, 3.0e-3], scale: log}
targets:
  - name: onset at 1800 rpm (Figs 3.2, 3.5)
    scenario: thesis_ramp
    metric: onset_speed_rpm
    value: 1800
    unit: rpm
  - name: spool cracks 60 s (330 rpm) before the onset (Fig 3.4)
    scenario: thesis_ramp
    metric: cracking_speed_rpm
    value: 1470
    unit: rpm
    weight: 0.1           # derived from a figure's time axis, not a stated speed: a weak target
  - name: plateau 1 pu (Figs 3.11-3.12, base)
    scenario: static
    series: gallery_pressure_pa
    at_rpm: 3000
    value: 1.0
    unit: pu
  - name: valve opening 0.2 pu in regulation (Fig 3.9)
    scenario: static
    series: valve_opening_pu
    at_rpm: 2500
    value: 0.2
    unit: pu
  - name: ring spring x0.5 -> 0.93 pu (Fig 3.12)
    scenario: static
    series: gallery_pressure_pa
    at_rpm: 3000
    overrides: {ring.spring_rate: {scale: 0.5}}
    value: 0.93
    unit: pu
    weight: 2             # the one quantitative sensitivity the thesis states
  - name: jet x2 loses regulation (Fig 3.13)
    scenario: static
    series: eccentricity_pu
    at_rpm: 3000
    overrides: {orifice.diameter: {scale: 2.0}}
    value: 1.0
    unit: pu
    weight: 2
fit: {starts: 6, max_evaluations: 40}
