# The identification settings of pneubot's joint models, as data. `./pneubot identify` takes its
# defaults from `paper` and, with --shipped, the settings behind config/servo.yaml's model of the
# joint from `shipped`; the bench uses `paper` for experiment 2 and `shipped` to identify a joint
# at another control rate (experiment 6 at 250 Hz, for a model that cannot be converted).
# Every run: the simulator (config/sim.yaml) at 100 Hz about the home pose with the joint at its
# linkage reference angle, a weak PI holding the pose, a PRBS of +-amplitude_v (V) on the
# linearised input u_des whose shortest level is `hold` samples, and a least-squares ARX fit
# A(z^-1) theta = z^-delay B(z^-1) u_des with na A and nb B coefficients.
pneubot_identify:
  duration_s: 20.0            # s of simulated excitation
  seed: 0                     # of the PRBS and of the simulator's sensor noise
  # The paper's form of Eq. (1) (one B coefficient): joint3 gives a1 -1.7591, a2 0.7589, b 0.0859.
  paper: {joint: joint3, hold: 3, amplitude_v: 0.04, na: 2, nb: 1, delay: 2}
  # The models of config/servo.yaml, pole_placement.<joint>: two B coefficients (z^-2, z^-3), the
  # hold's half sample that the paper's one-b form misses (the paper's fast poles designed on the
  # one-b model limit-cycle on the simulator; designed on these they do not).
  # joint3 with a white PRBS of 0.02 V (hold 1): the paper's fast poles are designed on it, and how
  # far the demand response stays the same with H (bench experiment 3) is how well the model fits
  # the plant at the step's frequencies and amplitude: H changes the rise time by -4.9 % (first
  # order) and -6.7 % (second) on this model, by -14 and -17 % on a hold 3, 0.04 V one.
  # joint1 and joint2 keep hold 3 at 0.04 V: white-PRBS models of them overshoot a 0.1 rad step by
  # 36-46 %.
  shipped:
    joint1: {hold: 3, amplitude_v: 0.04, na: 2, nb: 2, delay: 2}
    joint2: {hold: 3, amplitude_v: 0.04, na: 2, nb: 2, delay: 2}
    joint3: {hold: 1, amplitude_v: 0.02, na: 2, nb: 2, delay: 2}
