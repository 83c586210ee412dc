# pneubot_sim: the simulated robot and patient. Units in each comment.
# Loaded by the sim node (plant: section through the sim_config_file parameter) and by the batch API.
#
# Calibration (README, "The simulator"): with these values, joint3 with its linearising element,
# identified at 100 Hz by least squares with the paper's structure (ARX, a1 a2, one b, delay 2),
# gives a1 = -1.761, a2 = 0.761, b = 0.0850 noise-free, and -1.756, 0.756, 0.0857 with the
# potentiometer noise below and a 0.04 V PRBS (paper: -1.76, 0.76, 0.0845). The command answering
# sample k acts from sample k+1 (one sample of computation plus the hold): the two-sample delay.
plant:
  control_rate_hz: 100.0            # Hz, sensor sample and valve command rate
  physics_rate_hz: 1000.0           # Hz, integration rate (a whole multiple of the control rate)
  valve_lag_s: 0.002                # s, first-order lag of each chamber pressure
  valve_delay_s: 0.001              # s, transport delay from command to valve
  flow_damping_nm_s_per_rad: [12.75, 12.75, 7.27]  # N.m.s/rad, pressure droop of the flow-limited valves, on the joint (see plant.py)
  viscous_n_s_per_m: [20.0, 20.0, 20.0]          # N.s/m, seal viscous friction (low-friction cylinder)
  coulomb_n: [2.0, 2.0, 2.0]        # N, seal Coulomb friction
  coulomb_v_eps_m_per_s: 0.002      # m/s, smoothing of the Coulomb term
  limit_stiffness_nm_per_rad: 2000.0    # N.m/rad, end stops beyond the URDF joint limits
  limit_damping_nm_s_per_rad: 20.0      # N.m.s/rad
  pot_noise_rad: 0.0005             # rad, potentiometer Gaussian noise (1 sigma)
  pot_resolution_rad: 0.0002        # rad, potentiometer quantisation step (about 14 bits over 3.3 rad)
  force_noise_n: 0.15               # N, force sensor Gaussian noise per channel (1 sigma)
  force_bias_n: [0.4, -0.3, 0.2]    # N, force sensor bias per channel (ft_sensor x, y, z): tare removes it
  crosstalk: [[0.0, 1.5, 0.0], [1.0, 0.0, 0.0]]  # N per N.m: moment at the sensor into force channels x, y
  crosstalk_enabled: true           # the paper's main error source; off for fidelity checks
  handle_offset_m: 0.08             # m, the patient's grip above the sensor origin (makes the moment)
  handle_mass_kg: 0.0               # kg, [0, 5]: the handle's weight the sensor reads in every pose (0: a weightless handle,
                                    # the benchmark's figures; ./pneubot calibrate force --loads --sim puts one on to identify)
  handle_com_m: [0.0, 0.0, 0.05]    # m, the handle's centre of mass in the ft_sensor frame
  initial_q: [0.0, 0.7380294, -1.9133967]  # rad, start pose: the home end-point (-0.10, 0.45) m
  # A plant that differs from the controllers' model (docs/method.md, "A plant that differs from
  # its model"); the controllers keep the nominal model. Defaults: the nominal plant.
  link_mass_scale: [1.0, 1.0, 1.0]  # x, [0.5, 2] per joint: mass and inertia of each moving body (link, counterweight, parts fixed to it)
  arm_mass_kg: 0.0                  # kg, [0, 10]: the patient's arm resting on the handle, a point mass at the ft_sensor origin
  arm_mass_scale: 1.0               # x, [0, 3]: times arm_mass_kg
  friction_scale: 1.0               # x, [0, 10]: times viscous_n_s_per_m and coulomb_n (the seals)
  valve_gain_scale: 1.0             # x, [0.1, 3]: times the valves' pressure gain (config/robot.yaml)
  extra_delay_samples: 0            # control periods, [0, 10]: added to valve_delay_s
  pot_noise_scale: 1.0              # x, [0, 10]: times pot_noise_rad
