# pneubot_driver: the hardware driver (src/pneubot_driver/pneubot_driver/driver_config.py
# lists every parameter with its unit and range). ROS parameter file:
#   python scripts/run_driver.py --ros-args --params-file my_rig.yaml
# Parameters marked (structure) are read-only; the others may be set while the node is
# unconfigured and apply at the next configure. The safety thresholds come from
# config/safety.yaml (shared with pneubot_sim; parameter safety_config_file), and, as in
# the sim, timeouts.command|demand|sensor|late_cycles and limits.force|stop_time override it.
#
# The rig this file describes: a Modbus/TCP analog I/O module with six 0-10 V inputs
# (three potentiometers, three force-amplifier channels) and six 0-10 V outputs (two
# proportional pressure valves per joint). Replace the address, the register map and
# the calibration with your rig's; `./pneubot calibrate joints|force` writes the
# calibration part.
pneubot_driver:
  ros__parameters:
    rate_hz: 100.0              # Hz (structure): one read and one write per period
    autostart: false            # configure and activate at start-up (else: lifecycle services)
    joints: [joint1, joint2, joint3]     # (structure), as in urdf/pneubot.urdf
    backend: modbus             # (structure) modbus | loopback
    io:
      inputs: [pot1, pot2, pot3, force_a, force_b, force_c]                          # (structure)
      outputs: [valve1_ext, valve1_ret, valve2_ext, valve2_ret, valve3_ext, valve3_ret]  # (structure)
      connect_timeout: 1.0      # s: a device that does not answer within this fails configure
      backoff_initial: 0.1      # s: first wait before a reconnect after an I/O error (doubles)
      backoff_max: 2.0          # s: longest wait between reconnect attempts
    loop:
      late_tolerance: 0.5       # periods: a cycle later than this is counted late (safety: late cycles)
      velocity_cutoff: 10.0     # Hz: low-pass of the joint velocity estimate (float-state damping)
      stats_period: 10.0        # s: loop-period statistics in the log and on /diagnostics

    modbus:
      host: 127.0.0.1           # the I/O module: set your rig's address (loopback here, for a local emulator)
      port: 502
      device_id: 1              # Modbus unit identifier
      timeout: 0.03             # s: longest wait for one response; = timeouts.sensor (its maximum), so a
                                #   stall shorter than that is ridden through (test_faults_sensor_driver.py)
      data_type: int16          # (structure) int16 | uint16 | int32 | uint32 | float32
      word_order: big           # (structure) 32-bit values: big (high word first) | little
      input_registers: [0, 1, 2, 3, 4, 5]     # (structure) function code 4, per io.inputs channel
      output_registers: [0, 1, 2, 3, 4, 5]    # (structure) function code 16, per io.outputs channel
      # Counts <-> volts: a straight line through two points, from the module's data sheet
      # (here a 15-bit 0-10 V channel: 0 counts = 0 V, 32767 counts = 10 V).
      input_counts: [0.0, 32767.0]
      input_volts: [0.0, 10.0]
      output_counts: [0.0, 32767.0]
      output_volts: [0.0, 10.0]
      watchdog:
        # The module's own output watchdog, if its register map has one: at configure the
        # driver writes each output's fallback value (u = 0: every valve at v_eq, equal
        # chamber pressures) to safe_registers and then the time, so the module falls
        # back by itself if the driver dies. -1: the module has none (its outputs then
        # keep their last values when the link drops).
        time_register: -1       # (structure) holding register of the watchdog time
        time: 0.2               # s: silence after which the module falls back
        time_unit: 0.001        # s per count of the time register (ms)
        # safe_registers: [16, 17, 18, 19, 20, 21]   # (structure) one per io.outputs channel

    loopback:
      file: ''                  # CSV/npz recording (t and one column per io.inputs channel)
      loop: true

    force:
      source: analog            # (structure) analog (amplifier on the I/O module) | rdt (ATI Net F/T)
      channels: [force_a, force_b, force_c]   # (structure)
      # N/V, 3 x len(channels), row after row: rows Fx, Fy, Fz (as the sensor ships it).
      # A placeholder: run ./pneubot calibrate force, or copy the sensor's certificate.
      matrix: [20.0, 0.0, 0.0,
               0.0, 20.0, 0.0,
               0.0, 0.0, 20.0]
      tare_samples: 20          # samples averaged by /ft_sensor/tare (0.2 s at 100 Hz)
    rdt:                        # force.source: rdt
      host: 127.0.0.1           # the Net F/T: set your sensor's address
      port: 49152
      counts_per_force: 1000000.0    # counts/N: from the sensor's configuration page
      counts_per_torque: 1000000.0   # counts/(N*m): idem (RDT does not carry them)
      timeout: 0.1              # s: sensor silent this long = link lost
      status_error_mask: 4294967295  # status-word bits that flag a record as bad (all)

    valves:
      # Proportional pressure valves, 0-10 V input for 0-10 bar (gauge): 1e5 Pa per volt.
      # Equilibrium: v_eq = (p_eq - p_atm) / pa_per_volt = (3.5e5 - 1.013e5) / 1e5 = 2.49 V,
      # gain: g = k_v / pa_per_volt = 2.45e6 / 1e5 = 24.5 V/V (config/robot.yaml valves),
      # so u = +/-0.12 V asks each valve for +/-2.94 V about v_eq; the retract side clamps
      # at 0 V (atmosphere) for |u| > 0.10 V, as the model's chamber pressure clamps at
      # p_atm, and is reported as saturation in /valve_state.
      pa_per_volt: 100000.0     # Pa/V: for the set-point pressures in /valve_state
      joint1: {extend: valve1_ext, retract: valve1_ret, v_eq: 2.49, gain: 24.5, v_min: 0.0, v_max: 10.0}
      joint2: {extend: valve2_ext, retract: valve2_ret, v_eq: 2.49, gain: 24.5, v_min: 0.0, v_max: 10.0}
      joint3: {extend: valve3_ext, retract: valve3_ret, v_eq: 2.49, gain: 24.5, v_min: 0.0, v_max: 10.0}

    calibration:
      # theta = gain * (volts - offset); a single-turn 340 degree potentiometer on 10 V gives
      # 5.93 rad / 10 V = 0.593 rad/V. Readings outside [volts_min, volts_max] count as a
      # failed angle (broken wire). Optional per joint: table_volts / table_rad (at least 2
      # points) replace offset and gain. Placeholders: run ./pneubot calibrate joints.
      joint1: {channel: pot1, offset: 5.0, gain: 0.593, volts_min: 0.1, volts_max: 9.9}
      joint2: {channel: pot2, offset: 5.0, gain: 0.593, volts_min: 0.1, volts_max: 9.9}
      joint3: {channel: pot3, offset: 5.0, gain: 0.593, volts_min: 0.1, volts_max: 9.9}
