# Parameters of `python -m wipe_sim.node` (see PARAMETERS in wipe_sim/node.py).
# The sim is the clock source: it never uses sim time itself.
/**:
  ros__parameters:
    real_time_factor: 1.0  # simulated seconds per wall second; <= 0: as fast as the machine allows
    physics_rate: 240.0  # physics steps per simulated second (Hz)
    state_rate: 120.0  # rate of /joint_states, /odom and /wiper/wrench (Hz, sim time)
    clock_rate: 120.0  # rate of /clock (Hz, sim time; 0: every physics step)
    camera_rate: 5.0  # rate of the RGB-D images and camera_info (Hz, sim time; 0: off)
    lidar_rate: 5.0  # rate of /lidar/points (Hz, sim time; 0: off)
    dirt_truth_rate: 2.0  # rate of /sim/dirt_truth (Hz, sim time; 0: off)
    gui: false  # open the PyBullet GUI (needs a display)
    task: crumbs  # dirt of the scene: crumbs | spills
    seed: 0  # seed of the random scene parts (chair poses, dirt, absorption)
    table_pose: [0.6, -0.5, 0.75, 0.0]  # table frame in the world: x, y, z of the top (m), yaw (rad)
    table_size: [1.0, 1.0]  # table width and depth (m)
    chairs: [0.0]  # chair poses x, y, yaw (world; 3 numbers per chair); [0.0] or []: two random chairs
    bin_xy: [0.0]  # bin centre x, y (world); [0.0] or []: beside the table's +y edge
    n_particles: 0  # number of dirt particles; 0: the task's default (300 crumbs, 250 spill particles)
    boxes: [0.0]  # extra box obstacles on the floor, 6 numbers each: cx, cy, sx, sy, sz, yaw (world); [0.0]: none
    base_start: [0.0, 0.0, 0.0]  # initial base pose x, y, yaw (world)
    camera_width: 160  # image width (px); 160x120 renders in ~15 ms, 320x240 in ~60 ms (benchmarks/bench_world.py)
    camera_height: 120  # image height (px)
    camera_vfov: 45.0  # vertical field of view (deg)
    lidar_azimuth_rays: 225  # LiDAR rays per beam
    lidar_fov: 240.0  # LiDAR horizontal field of view (deg)
    lidar_elevations: [-8.0, -4.0, 0.0, 4.0, 8.0, 12.0, 16.0, 20.0]  # LiDAR beam elevations (deg)
    pad_stiffness: 750.0  # pad contact stiffness per contact point (N/m; a flat pad has 4: ~3000 N/m in all)
    pad_damping: 60.0  # pad contact damping per contact point (N s/m)
    spill_absorption_rate: 2.0  # lambda: absorption rate of a spill particle touching the pad (1/s)
    command_timeout: 0.1  # brake the base (hold the arm) when no /cmd_vel (/arm/joint_commands) came for this long (s of both sim and wall time; 0: never); wipe_control streams both at /clock's rate, 120 Hz
