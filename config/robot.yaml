# The robot model's configuration beyond the URDF (pneubot_description reads it).
# Units in each comment. Link lengths and masses live in urdf/pneubot.urdf only.
joints: [joint1, joint2, joint3]
controlled: [joint2, joint3]        # the 2-DOF end-point stack; joint1 is held
hold:
  joint1: 0.0                       # rad, joint1 demand held by its own servo loop
elbow: up                           # IK branch: up = joint3 < 0 (elbow above the line shoulder-hand)
home:                               # task frame (m): x vertical up, y horizontal reach from joint2
  x: -0.10
  y: 0.45
workspace:                          # task-frame box the end-point may occupy (m)
  x_min: -0.45
  x_max: 0.35
  y_min: 0.25
  y_max: 0.70

# Per joint: a double-acting cylinder on a triangle linkage. The cylinder runs from a
# mount on the proximal link at distance a_m from the joint axis to a mount on the
# distal link at distance b_m; the angle between the two mount rays is theta + phi0_rad.
# Cylinder length l = sqrt(a^2 + b^2 - 2ab cos(phi)); torque arm r = dl/dtheta =
# a b sin(phi) / l. ref_rad is the angle at which the linearising gain g = r / r(ref) is 1.
linkage:
  joint1: {a_m: 0.08, b_m: 0.25, phi0_rad: 1.70, ref_rad: 0.0}
  joint2: {a_m: 0.08, b_m: 0.25, phi0_rad: 1.20, ref_rad: 0.50}
  joint3: {a_m: 0.06, b_m: 0.08, phi0_rad: 3.45, ref_rad: -1.55}

# Cylinder and valves, shared by the sim (plant) and the controllers (torque per volt).
cylinder:
  joint1: {area_m2: 8.04e-4}        # m^2, 32 mm bore, through-rod (equal areas)
  joint2: {area_m2: 8.04e-4}
  joint3: {area_m2: 1.116e-3}      # m^2, 37.7 mm bore: the shorter linkage needs more force
valves:
  pressure_gain_pa_per_v: 2.45e6    # Pa/V: chamber pressure P_eq +/- k_v * u
  p_eq_pa: 3.5e5                    # Pa (absolute), equilibrium chamber pressure
  p_supply_pa: 6.0e5                # Pa (absolute)
  p_atm_pa: 1.013e5                 # Pa (absolute)
  u_limit_v: 0.12                   # V, control input saturation (+/-), valve range
