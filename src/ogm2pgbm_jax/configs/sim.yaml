# Simulator defaults (ogm2pgbm_jax.sim.SimConfig), spelled out.
# Metres, seconds, radians.  Any subset of these keys may be given; command-line options
# (--world, --agents, --seed, --duration) override.
# Use: simulate --config sim

world: empty            # empty | reality | disaster
num_agents: 0           # walking humans (the suite: 5, or 6 in disaster)
agent_mode: auto        # auto (evacuate in disaster, else exit) | exit | evacuate
duration: 120.0         # seconds
seed: 0
rate: 200.0             # ground-truth / simulation rate, Hz (a multiple of 40 and 50)
start_time: 1700000000  # Unix time of stamp 0 (whole seconds)
T_base_laser: [0.0, 0.0, 0.0]
chunk: 256              # scans per ray-casting call (tuning only)

lidar:                  # Hokuyo UST-10LX: 270 deg, 0.25 deg steps, 0.06-10 m, 40 Hz
  num_beams: 1081
  angle_min: -2.356194490192345
  angle_increment: 0.004363323129985824
  range_min: 0.06
  range_max: 10.0
  scan_time: 0.025
  name: hokuyo_ust10lx

lidar_noise:            # sigma = range_sigma + range_sigma_per_m * r (1 cm at 0 m, 3 cm at 10 m)
  range_sigma: 0.01
  range_sigma_per_m: 0.002
  dropout: 0.005        # probability of no return per beam

robot:                  # holonomic base (SUMMIT-XL-like) and its navigation
  radius: 0.35
  max_speed: 1.0
  max_accel: 0.8
  max_lateral_accel: 0.8
  max_yaw_rate: 1.2
  max_yaw_accel: 2.5
  dwell: 0.3            # seconds at each room goal
  safety_margin: 0.05   # never closer than radius + human radius + this
  zone: 0.9             # the space it claims around itself and its path ahead
  zone_ahead: 1.5
  lookahead: 0.3        # brakes for humans within its braking distance + this
  patience: 4.0         # seconds held by humans before it plans round them
  goal_tolerance: 2.0   # a goal this close (inside its room) counts as reached when blocked

odometry:               # nav2 omni-model noise per 20 ms step, plus drift; IMU yaw rate
  rate: 50.0
  alpha1: 0.005
  alpha2: 0.0005
  alpha3: 0.005
  alpha4: 0.005
  alpha5: 0.002
  scale_std: 0.01       # wheel-scale error (1 + N(0, scale_std))
  yaw_bias_std: 0.001   # rad/s
  yaw_bias_walk: 0.0002 # rad/s/sqrt(s)
  imu_rate: 100.0
  imu_bias_std: 0.0005
  imu_noise_std: 0.005

agents:                 # walking humans at the scan plane
  radius: 0.25
  shape: legs           # legs | ellipse
  leg_radius: 0.065
  leg_spread: 0.11
  swing: 0.14
  stride: 1.3
  half_depth: 0.14      # ellipse semi-axes
  half_width: 0.24
  speed: [1.0, 1.4]
  evacuate_speed: [1.5, 2.5]
  turn_after: 1.5

world_config:           # densities of the generated Scan-BIM deviations
  wall_furniture: 0.15  # fraction of wall length lined with cabinets, shelves, desks
  table_area: 14.0      # m^2 per table (with chairs)
  clutter_area: 14.0    # m^2 per box / bin / plant
  wall_shifts: 3.0      # per 100 m^2
  shift_cm: [3.0, 8.0]
  partitions_added: 1.0
  partitions_removed: 0.7
  glass_pieces: 1.0
  keep_margin: 0.15
  disaster_upright: 1.0
  collapse_fraction: 0.35
  rubble_area: 6.0
  fallen_area: 6.0
  debris_density: 1.2   # fragments per m^2
  blocker_area: 8.0
  disaster_keep_margin: 0.06
