# Parameters of the WN&CNets pipeline. SI units; every key is required (paperlib.config).

seed: 2024                      # master seed; every random draw uses (seed, stage, item index)
d_tol_m: 0.2                    # waypoint pass tolerance d_tol (paper Sec. II-B)

vehicle:                        # the paper's vehicle: < 200 g, thrust-to-weight ~2.2 (README: sources)
  mass_kg: 0.195                # all-up mass m
  thrust_min_N: 0.1             # idle thrust (rotors never stop in flight)
  thrust_max_N: 4.2             # max collective thrust: TWR = 4.2 / (0.195 * 9.81) = 2.20
  inertia_kgm2: [1.5e-4, 1.5e-4, 2.6e-4]  # diag(J): point-mass estimate of a 3-inch frame
  drag_per_s: [0.3, 0.3, 0.1]   # diag(D) of the linear rotor-drag term R D R^T v
  omega_max_rad_s: [10.0, 10.0, 3.0]      # body-rate bound |omega|
  torque_max_Nm: [0.05, 0.05, 0.01]       # body-torque bound |tau|

box:                            # flight box for sampling (paper Sec. III-B)
  min_m: [-5.0, -5.0, 0.4]      # lower corner
  max_m: [5.0, 5.0, 2.0]        # upper corner

sim:                            # closed-loop simulator (paper Sec. III-B)
  dt_s: 0.0025                  # RK4 integration step
  control_period_s: 0.01        # controller period (100 Hz, as in the paper's flights)
  rate_gain_per_s: [100.0, 100.0, 50.0]   # P gain of the body-rate loop: tau = J K (omega_c - omega)
  thrust_tau_s: 0.0             # first-order thrust time constant (0 = thrust follows the command)
  delay_s: 0.03                 # observation delay (paper: ~30 ms)
  arrival_radius_m: 0.2         # t_f = first time within this distance of the final waypoint

planner:                        # time-optimal planner (CasADi + IPOPT)
  nodes_per_m: 8.0              # shooting nodes per metre of straight-line leg length
  nodes_min: 20                 # fewest nodes per leg
  nodes_max: 80                 # most nodes per leg
  nodes_step: 10                # node counts are rounded up to this step (solvers are cached per count)
  rk4_substeps: 1               # RK4 steps per shooting interval
  max_iter: 3000                # IPOPT iteration cap
  tol: 1.0e-6                   # IPOPT convergence tolerance
  max_cpu_s: 600.0              # IPOPT wall-time cap per solve
  linear_solver: mumps          # IPOPT linear solver
  yaw_rate_max_rad_s: 0.0       # planner's yaw-rate bound (<= vehicle's); 0: no yaw motion (README)
  codegen: true                 # compile the NLP to C once (cached in ~/.cache/paperlib or $PAPERLIB_CACHE)
  codegen_flags: "-O1"          # C compiler flags for that code
  validate_tol_m: 0.02          # max position error when the solution is re-integrated finely

dataset:                        # CPC dataset and state-control pairs (paper Sec. II-C, eqs. 6-7)
  n_tasks: 5000                 # two-waypoint tasks hover -> wp1 (within d_tol) -> hover at wp2 (paper: 37044)
  d_tol_m: 0.1                  # the training plans pass wp1 within this: a margin to d_tol_m for the net (README), m
  min_leg_m: 1.0                # both legs at least this long (tasks are resampled until they are), m
  shard_size: 20                # task indices per shard: one Dask task and one Parquet shard each
  n_workers: 0                  # local Dask worker processes (1 thread each); 0 = one per CPU core
  scheduler_address: ""         # existing Dask scheduler, e.g. "tcp://10.0.0.1:8786"; "" = local cluster
  delay_s: 0.03                 # observation delay d of the pairs (whole multiple of sim.control_period_s), s
  hover_tail_s: 0.3             # hover at wp2 appended after t_f to the pairs, s
  val_fraction: 0.1             # share of trajectories (never pairs) held out for validation
  heading_range_deg: 0.0        # desired headings at wp1/wp2 uniform in +-this (0: free heading, paper default)
  rate_cost_s2: 0.0             # w of w * integral |omega|^2 dt added to the plans' time (0: minimum time; README: Dataset)
  yaw_rate_cost_s2: 0.0         # w of w * integral omega_z^2 dt on the yaw rate alone, added to the above (README: Headings)
  heading_hold_nodes: 0         # with headings: the wp1 heading also held at this many nodes either side of the pass (0: paper eq. cpc:yaw)
  heading_hold_deg: 5.0         # ... within this, deg (README: Headings)
  targets: state                # what the net learns: state (the plan at t + dt, paper eq. 7) | rate_loop (the commands that replay the plan; README: Dataset)

train:                          # WN&CNet (paper Sec. II-D; widths not given there, G&CNet-like)
  hidden: [128, 128, 128]       # hidden layer widths
  activation: softplus          # softplus | relu | tanh
  epochs: 80                    # at most this many epochs
  batch_size: 1024              # pairs per Adam step
  lr: 0.002                     # initial Adam learning rate
  lr_factor: 0.5                # LR multiplied by this on a validation plateau
  lr_patience: 3                # epochs without improvement before the LR drops
  patience: 10                  # early stop after this many epochs without improvement
  weight_decay: 0.0             # Adam weight decay
  input_noise: 0.02             # std of Gaussian noise on normalised inputs (robustness off the plans)
  symmetry_augment: true        # each pair under one of its 8 x-y symmetries, drawn per epoch (README)
  device: auto                  # auto (CUDA when present) | cpu | cuda
  pass_radius_m: 0.3            # wp1 counts as passed after a closest approach this close (DAgger: then plan to hover at wp2), m
  switch_after_pass: true       # true: once wp1 is passed the net's first target input is wp2 too, in pairs, relabels and flight (README)
  waypoint_window_s: 0.3        # the training pairs this close in time before a plan's wp1 or its end ...
  waypoint_weight: 1            # ... weigh this many times in the MSE (repeated; DAgger's relabels are not): 1 off, 4 the best variant measured (README)

dagger:                         # DAgger (Ross et al. 2011): the planner relabels the states the net visits (README)
  rounds: 3                     # relabel-and-retrain rounds (0: the net of the train stage is final)
  n_tasks: 2500                 # dataset tasks flown by the net per round (the first ones; train and val)
  states_per_task: 2            # states of each flight, uniform in time until the arrival, planned from
  horizon_s: 0.4                # pairs kept from each new plan: its first this many seconds (the pairs' delay skipped), s
  t_max_s: 8.0                  # time limit of those flights, s
  epochs: 30                    # at most this many fine-tuning epochs per round (early stop as in train)
  lr: 0.0005                    # Adam learning rate of the fine-tuning (from the train stage's weights)

sim_compare:                    # held-out benchmark (paper Sec. III-B)
  n_tasks: 1000                 # two-waypoint tasks, planned and flown
  task_seed: 77                 # seed of these tasks (differs from the training seed)
  t_max_s: 8.0                  # a flight not arrived by then has failed, s
  success_wp1_radius_m: 0.3     # success: arrives at wp2 and passes wp1 within this distance, m
  n_plot: 12                    # flights in the 3-D figure

delay_sweep:                    # paper Fig. delay
  delays_s: [0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.08]  # simulated observation delays, s
  t_max_s: 8.0                  # flight time limit, s

minco:                          # time-optimal MINCO through fixed waypoints (paper Sec. II-E; Wang et al. 2022)
  rho: 50000.0                  # time weight rho in rho*T + jerk energy + penalties (500: near minimum-jerk, 8.1 s on track7; README: MINCO), 1/s
  v_max_m_s: 12.0               # speed bound |v|, whole tracks and transition segments (CPC reaches ~9.3 m/s on track7), m/s
  tilt_max_rad: 1.2             # tilt bound (about 69 deg), rad
  tilt_rate_max_rad_s: 8.0      # bound on sqrt(omega_x^2 + omega_y^2) (vehicle allows 10), rad/s
  thrust_margin_N: 0.2          # thrust kept in [thrust_min + margin, thrust_max - margin], N
  w_speed: 1000.0               # weight of the cubic speed violation (0 disables)
  w_thrust: 10000.0             # weight of the cubic thrust violation (0 disables)
  w_tilt: 10000.0               # weight of the cubic tilt violation (0 disables)
  w_rate: 100.0                 # weight of the cubic tilt-rate violation (0 disables)
  pieces_per_segment: 1         # pieces between consecutive fixed points; their n-1 inner points are free (README: MINCO)
  samples_per_piece: 16         # trapezoid intervals per piece for the penalties
  init_speed_m_s: 3.0           # initial durations = piece length / this, m/s
  max_iter: 200                 # L-BFGS-B iteration cap
  gtol: 1.0e-6                  # L-BFGS-B projected-gradient tolerance
  ftol: 1.0e-10                 # L-BFGS-B relative cost-decrease tolerance
  backend: numpy                # cost evaluation: numpy (banded, scales with pieces) | casadi (one SX function; README: MINCO)

tracking:                       # flatness-based tracking controller (Faessler et al. 2017; paper Sec. III-A)
  kp_per_s2: [8.0, 8.0, 10.0]   # position gain (x, y, z), 1/s^2
  kv_per_s: [4.0, 4.0, 5.0]     # velocity gain (x, y, z), 1/s
  k_att_per_s: [8.0, 8.0, 4.0]  # attitude error -> body-rate gain (x, y, z), 1/s
  predict_delay: true           # predict the delayed observation forward with the past commands
  delay_s: 0.03                 # delay the predictor compensates (= sim.delay_s), s

hold:                           # terminal hover hold: the tracking controller takes the final hover (README)
  enabled: true                 # true: the tracking controller takes the final hover (handed over as `handover` says; false: the net alone)
  radius_m: 0.5                 # hand over within this distance of the final waypoint, m
  pass_radius_m: 0.5            # ... once the waypoint before it was passed within this, m
  speed_m_s: 1.0                # ... or, that waypoint missed, once slower than this, m/s
  check_s: 1.0                  # hover held: stays within check_radius_m for this long after arrival, s
  check_radius_m: 0.3           # (every stage reports it, with and without the hold), m
  yaw_rate_share: 0.9           # turn to a desired final heading at this share of the yaw-rate bound (0.5: 27 of 191 heading flights ended > 10 deg off, README)
  handover: overshoot           # radius: within radius_m (above; loses hovers the net holds, README); overshoot: where the net's own closed loop, predicted, would overshoot (README: Hover hold)
  overshoot_m: 0.3              # overshoot: hand over where the predicted largest distance after the arrival exceeds this, m (these three chosen on validation tasks: benchmarks/hold_tuning.py)
  predict_s: 1.0                # overshoot: the prediction's length, s
  predict_every: 4              # overshoot: start a prediction every n-th control step, run a share of it per step over n steps (the deploy tick: 26 of its 101 steps, README)
  recover: true                 # a first approach that misses wp1 (net's pass radius) is flown to rest at wp1, then the net flies on (README: Hover hold, the pass recovery)
  recover_miss_m: 1.0           # ... an approach closer than this counts as a miss (farther: no approach yet), m
  recover_recede_m: 0.05        # ... once the vehicle is this much farther from wp1 than its closest approach, m
  recover_done_m: 0.15          # ... handed back to the net (wp1 passed) within this distance of wp1, m
  recover_exit_m_s: 0.0         # ... the tracked reference passes wp1 towards wp2 at this speed (0: comes to rest at wp1), m/s

transition:                     # MINCO transition between WN&CNet flights (paper Sec. II-E)
  v_in_m_s: 4.0                 # speed criterion ('same direction'): enter the transition when the speed drops below this, m/s
  v_out_m_s: 7.0                # speed criterion: leave it where the predicted speed exceeds this, at the latest at transition.exit_reach (3.5: track7 4.91 s; README: transition exit), m/s
  a_in_m_s2: 6.0                # acceleration criterion (paper: 'opposite direction'): enter when |a| drops below this, m/s^2
  a_out_m_s2: 18.0              # acceleration criterion: leave where the predicted |a| exceeds this, m/s^2
  opposite_by: speed            # criterion of 'opposite direction' turns: acceleration (paper) | speed (README: transition criteria)
  pass_radius_m: 0.5            # the pair's first waypoint counts as passed within this distance, m
  rollout_t_max_s: 1.5          # net rollout from hover at the next waypoint that predicts p_out, s
  min_leg_s: 0.1                # the net flies at least this long after a hand-back, s
  minco_max_iter: 100           # L-BFGS iteration cap of the online MINCO solve (bounds T_p; track7 converges within 50)
  minco_rho: 500000.0           # time weight rho of the transition segments (5000: track7 5.71 s, T_p 12.5 ms; README: transition), 1/s
  minco_pieces_per_segment: 1   # pieces per segment of the transition segments (minco.pieces_per_segment is for whole tracks)
  minco_backend: compiled       # their cost evaluation: compiled (C, T_p) | casadi (no compiler) | numpy (the reference; README: transition)

multi_waypoint:                 # paper Tables I-III and the flower (Sec. III-C, III-D)
  t_max_s: 20.0                 # time limit of a 7-waypoint flight, s
  run_cpc: true                 # plan the CPC benchmark (multi-phase + warm CPC); false skips it
  moving_laps: 3                # passes start -> moving waypoint -> end, back and forth (paper: 3 laps)
  moving_dwell_s: 0.5           # hover at an endpoint after arriving before the next pass, s
  moving_t_max_s: 30.0          # time limit of one moving-waypoint flight (all laps), s
  flower_t_max_s: 40.0          # time limit of the flower flight, s
  pass_check_m: 0.3             # a waypoint counts as passed within this distance (E_max check, flower), m
  flower_min_speed_m_s: 0.5     # 'no hover': the speed from the first to the last petal point stays above this, m/s

heading:                        # WN&CNets with heading constraints (paper Sec. III-E, eq. cpc:yaw)
  n_tasks: 2000                 # heading-constrained dataset tasks (same generator, own folder)
  d_tol_m: 0.1                  # pass tolerance of their plans: the free-heading dataset's margin (README: Headings), m
  heading_range_deg: 90.0       # desired headings at wp1 and wp2 uniform in +-this, deg
  yaw_rate_max_rad_s: 3.0       # planner's yaw-rate bound for these tasks (the vehicle's), rad/s
  nodes_step: 20                # node counts rounded up to this (fewer solvers to compile)
  eval_n_tasks: 200             # held-out heading tasks, planned and flown
  task_seed: 78                 # seed of the held-out tasks
  t_max_s: 8.0                  # a flight not arrived by then has failed, s
  settle_s: 1.0                 # the final heading is read this long after the arrival, s
  success_wp1_radius_m: 0.3     # success: arrives and passes wp1 within this distance, m
  success_wp1_heading_deg: 20.0 # ... with the heading at wp1 within this, deg
  success_wp2_heading_deg: 10.0 # ... and the final heading within this, deg
  paper_start_m: [-2.0, -1.5, 1.0]   # the flight of paper Fig. exp5 (positions not given there: ours)
  paper_wp1_m: [0.0, 1.0, 1.4]
  paper_wp2_m: [2.0, -1.0, 1.0]
  paper_headings_deg: [-60.0, 0.0]   # heading at wp1 and at the final hover (paper), deg
  dagger_rounds: 2              # DAgger rounds for the heading net, with the dagger section's settings (0: behaviour cloning only; README: Headings)
  dagger_n_tasks: 250           # heading dataset tasks flown per round (dagger.states_per_task visits each)
  dagger_max_iter: 500          # IPOPT iteration cap of those plans (the dataset's 3000 let a failing plan run 20-80 s)
  free_pairs: true              # also train on the free-heading net's pairs (cpc_dataset, dagger) with zero heading errors (README)
  own_pairs_repeat: 2           # with free_pairs: the heading dataset's training pairs enter this many times (weight against the free ones)
  yaw_rate_cost_s2: 0.0         # the heading training plans' yaw-rate cost (measured at 1e-3, not adopted: README: Headings), s^2/rad^2
  heading_hold_nodes: 2         # the heading training plans' wp1 heading held at this many nodes either side of the pass (0: the paper's constraint alone; 2 since 25 December: README: Headings)
  heading_hold_deg: 5.0         # ... within this, deg
