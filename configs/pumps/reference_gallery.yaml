# configs/pumps/reference.yaml (the calibrated reference pump, same statics) with the oil volume of
# the lubrication circuit downstream of the pump: P_g becomes a state (docs/model.md, rows 8a-8d).
# Volume: an assumed, representative value for a 3.2 L diesel, not a measurement of one engine:
#   pump outlet passage and line to the filter head   ~  50 cm3
#   full-flow spin-on filter, oil-filled can            ~ 400 cm3
#   plate oil cooler                                    ~ 100 cm3
#   main gallery, 12 mm x ~450 mm                       ~  50 cm3
#   drillings to the main bearings, head supply, jets   ~ 100 cm3
#   total                                               ~ 700 cm3 = 7.0e-4 m3
# Bulk modulus: null -> oil.bulk_modulus (1 GPa); the filter can's and hoses' wall compliance and
# entrained air lower the effective value (gallery.bulk_modulus), which lengthens the time constant.
# Time constant of the gallery with the spool shut: tau = V g1 / K = 7e-4 x 4.566e8 / 1e9 = 0.32 ms.
name: reference_gallery
description: Representative 7-vane VDOP of a 3.2 L diesel, 5W-30 at 110 C, with a 0.7 L gallery+line volume; 1 pu = 3.0 bar gallery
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
spool:                          # damping null -> eq 2.14
  diameter: 0.012               # [m]
  mass: 0.010                   # [kg]
  spring_rate: 18279.6          # [N/m]
  precompression: 0.00107395    # [m]
  overlap: 0.0                  # [m]
  contact_length: 0.015         # [m]
  clearance: 15.0e-6            # [m]
  damping: 30.0                 # [N s/m]
valve:                          # thesis mode: poiseuille (eq 2.10)
  hole_diameter: 0.004          # [m]
  wall_thickness: 0.003         # [m]
  flow_law: combined            # poiseuille | orifice | combined
orifice:
  diameter: 0.00226695          # [m]
  discharge_coefficient: 0.611  # [-]
ring:                           # damping null -> contact_area*mu/clearance
  mass: 0.30                    # [kg]
  pilot_area: 6.0e-4            # [m2]
  spring_area: 6.0e-4           # [m2]
  spring_rate: 5000.0           # [N/m]
  precompression: 0.00634073    # [m]
  contact_area: 4.147e-3        # [m2]
  clearance: 30.0e-6            # [m]
  damping: 3700.0               # [N s/m]
per_unit:                       # bases for pu outputs
  pressure: 3.0e5               # [Pa]
  flow: 7.23e-4                 # [m3/s]
gallery:                        # V_g [m3] of gallery, filter, cooler and lines; bulk_modulus null -> oil.bulk_modulus
  volume: 7.0e-4                # [m3]
  bulk_modulus: null            # [Pa]
