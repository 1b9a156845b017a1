# The reference pump with its oil AND its circuit following the oil temperature (docs/model.md,
# "Oil temperature"): nu(T) by Walther, rho(T) linear, the gallery and OFCA laws (measured at 110 C)
# scaled by mu(T)/mu(110 C) (linear terms) and rho(T)/rho(110 C) (quadratic terms), the jet's C_d by
# Wuest's C_d(Re) (it leaves von Mises' 0.611 only for cold oil, Re < ~9).  At 110 C: reference_walther.yaml.
name: reference_temperature
description: The reference pump with oil, circuit laws and jet C_d following the oil temperature (laws as measured at 110 C); 5W-30
geometry:
  ring_radius: 0.028            # [m]
  rotor_radius: 0.024           # [m]
  height: 0.020                 # [m]
  vanes: 7                      # [-]
  vane_thickness: 0.0018        # [m]
  max_eccentricity: 0.0038      # [m]
  speed_ratio: 1.0              # [-]
oil:                            # nu(T) Walther 5W-30, rho(T) linear
  temperature_c: 110.0          # [degC]
  density_15c: 850.0            # [kg/m3]
  bulk_modulus: 1.0e9           # [Pa]
circuit:
  gallery_coefficients: [-3.04e4, 4.566e8]     # P_g = c0 + c1*Q [Pa], Q [m3/s], clamped >= 0
  ofca_coefficients: [0.0, 3.6e7, 8.1e10]      # dP = c0 + c1*Q + c2*Q^2 [Pa]
  control_flow_to_engine: true  # true | false
  reference_temperature_c: 110.0  # [degC] the laws above hold at 110 C; they follow mu(T), rho(T)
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
orifice:                        # C_d(Re) = min(0.611, 0.2 sqrt(Re))
  diameter: 0.00226695          # [m]
  discharge_coefficient: 0.611  # [-]
  cd_model: wuest               # constant | wuest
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
