# configs/pumps/reference.yaml (the calibrated reference pump, same statics) with the spring chamber
# compressible and the thesis' own damping formula (eq 2.14, damping: null) for spool and ring.
# Chamber: 9 cm3 of oil at maximum eccentricity = ring.spring_area (6 cm2) x 15 mm (the ring's 3.8 mm
# stroke, the spring's room and the drillings to the spool); its bulk modulus is the oil's
# (oil.bulk_modulus, 1 GPa: pure mineral oil is ~1.5-1.8 GPa, entrained air lowers it).
# What it does (docs/model.md, "Known behaviour"): the chamber damps the ring (the thesis damping's
# 95-135 Hz ring limit cycle is gone), but the spool's own ~215 Hz mode, damped by eq 2.14 at a damping
# ratio of ~0.01 only, is unstable from ~3000 rpm (a spool limit cycle with a small P_g ripple).
name: reference_chamber
description: The reference pump with a compressible spring chamber and the thesis damping (eq 2.14); 1 pu = 3.0 bar gallery
geometry:
  ring_radius: 0.028            # [m]
  rotor_radius: 0.024           # [m]
  height: 0.020                 # [m]
  vanes: 7                      # [-]
  vane_thickness: 0.0018        # [m]
  max_eccentricity: 0.0038      # [m]
  speed_ratio: 1.0              # [-]
oil:
  density: 797.5                # [kg/m3]
  kinematic_viscosity: 7.95e-6  # [m2/s]
  bulk_modulus: 1.0e9           # [Pa]
circuit:
  gallery_coefficients: [-3.04e4, 4.566e8]     # P_g = c0 + c1*Q [Pa], Q [m3/s], clamped >= 0
  ofca_coefficients: [0.0, 3.6e7, 8.1e10]      # dP = c0 + c1*Q + c2*Q^2 [Pa]
  control_flow_to_engine: true  # true | false
spool:                          # damping null -> eq 2.14 (0.24 N s/m)
  diameter: 0.012               # [m]
  mass: 0.010                   # [kg]
  spring_rate: 18279.6          # [N/m]
  precompression: 0.00107395    # [m]
  overlap: 0.0                  # [m]
  contact_length: 0.015         # [m]
  clearance: 15.0e-6            # [m]
  damping: null                 # [N s/m]
valve:                          # thesis mode: poiseuille (eq 2.10)
  hole_diameter: 0.004          # [m]
  wall_thickness: 0.003         # [m]
  flow_law: combined            # poiseuille | orifice | combined
orifice:
  diameter: 0.00226695          # [m]
  discharge_coefficient: 0.611  # [-]
ring:                           # damping null -> contact_area*mu/clearance (0.88 N s/m)
  mass: 0.30                    # [kg]
  pilot_area: 6.0e-4            # [m2]
  spring_area: 6.0e-4           # [m2]
  spring_rate: 5000.0           # [N/m]
  precompression: 0.00634073    # [m]
  contact_area: 4.147e-3        # [m2]
  clearance: 30.0e-6            # [m]
  damping: null                 # [N s/m]
per_unit:                       # bases for pu outputs
  pressure: 3.0e5               # [Pa]
  flow: 7.23e-4                 # [m3/s]
chamber:                        # V2 = volume - spring_area x_r; bulk_modulus null -> oil.bulk_modulus
  compressible: true            # true | false
  volume: 9.0e-6                # [m3]
  bulk_modulus: null            # [Pa]
