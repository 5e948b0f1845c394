# Parameters of `python -m wipe_control.node` (see PARAMETERS in wipe_control/node.py).
/**:
  ros__parameters:
    use_sim_time: true
    control_rate: 250.0  # control loop rate (Hz, wall clock)
    feedback_rate: 20.0  # action feedback rate (Hz)
    force_setpoint: 10.0  # normal force while wiping (N), used when a goal's setpoint is 0
    force_ramp: 0.6  # seconds for the force setpoint to rise from the force felt at the landing (or 0) at the contact start
    force_window: 2.0  # seconds around the contact window in which the measured force drives the admittance
    approach_offset: 0.0  # the pad arrives this far (m) above its planned path at the contact start; the admittance lowers it
    landing_force: 3.0  # force (N) at which a pad touching the table within force_window before the contact window counts as landed
    landing_time: 0.03  # seconds the force must hold landing_force for a landing
    landing_height: 0.025  # a landing needs the plan's pad within this (m) above its depth at the contact start
    hold_depth: true  # while pressing, the admittance alone sets the pad's depth along the table normal
    level_pad: true  # near the contact, turn the pad's long side level with the table (the plan's roll dropped, its pitch kept)
    level_fade: 0.5  # seconds over which level_pad fades out once it drives a joint to its limit
    pad_half_size: [0.025, 0.15]  # half extents (m) of the pad's face along wiper x and y
    force_limit: 25.0  # abort above this normal force (N) held for force_limit_hold
    force_limit_hold: 0.03  # seconds the force must stay above force_limit before the abort (impacts read high for ms)
    watchdog_timeout: 0.2  # abort when joint states, base pose or wrench are older than this (s, wall clock)
    tracking_error_bound: 0.05  # abort when the end-effector position error exceeds this near the table (m)
    transit_tracking_error_bound: 0.15  # the same bound while the pad is in the air, away from the table (m)
    contact_margin: 1.5  # seconds around the contact window in which the near-table bound applies
    first_message_timeout: 2.0  # how long a goal waits for a sensor stream never heard yet (s, wall clock)
    retract_distance: 0.03  # on a stop with the pad loaded, raise it this far along the table normal (m)
    admittance_mass: 1.0  # admittance virtual mass M (kg)
    admittance_damping: 300.0  # admittance virtual damping D (N s/m)
    admittance_stiffness: 0.0  # admittance stiffness K while pressing (N/m)
    release_stiffness: 2000.0  # stiffness pulling the offset to 0 outside contact (N/m)
    max_offset: 0.03  # largest pad offset into the table (m)
    min_offset: -0.03  # largest pad offset away from the table (m, negative)
    max_offset_speed: 0.05  # largest pad offset rate (m/s)
    contact_stiffness: 3000.0  # expected contact stiffness k_c (N/m): the pad moves in at the setpoint's rate / k_c while it ramps
    force_cutoff_hz: 5.0  # low-pass cut-off on the measured force (Hz, 0: off)
    base_k_x: 2.0  # base along-track gain (1/s)
    base_k_y: 100.0  # base cross-track gain (1/m^2)
    base_k_psi: 3.0  # base heading gain (1/s)
    max_linear: 0.5  # base forward speed limit (m/s)
    max_angular: 1.0  # base yaw rate limit (rad/s)
    ik_damping: 0.1  # largest damping of the least-squares steps to arm joints
    ik_singular_threshold: 0.1  # arm Jacobian singular value below which damping starts
    ik_iterations: 3  # Gauss-Newton steps per control tick for the arm target
    interpolation: "cubic"  # trajectory interpolation: linear | cubic
    arm_compensates_base: true  # the arm absorbs the base pose error so the pad stays on its path
    slow_down_error: [0.03, 0.1]  # tool errors (m) between which the trajectory clock slows to min_time_scale
    min_time_scale: 0.25  # slowest rate of the trajectory clock
    base_smoothing: 0.4  # width (s) of the moving average of the plan the base tracks
    base_error_filter: 0.05  # time constant (s) of the low-pass on the base pose error the arm makes up for
    urdf_path: ""  # robot URDF; empty: wipe_sim.robot.urdf_path()
