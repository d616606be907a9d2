# AMCL with the paper's settings plus recovery, for global localization and kidnapping.
# Recovery by random injection with nav2's recommended averages (alpha_slow 0.001,
# alpha_fast 0.1).  ROS 1 parameter names, read unchanged.
# Use: localize --method amcl --global --config amcl_recovery
odom_model_type: omni
odom_alpha1: 0.2
odom_alpha2: 0.2
odom_alpha3: 0.8   # translation noise
odom_alpha4: 0.2
odom_alpha5: 0.1
laser_model_type: likelihood_field
laser_max_beams: 30
laser_z_hit: 0.5
laser_z_short: 0.05
laser_z_max: 0.05
laser_z_rand: 0.5
laser_sigma_hit: 0.2
laser_lambda_short: 0.1
laser_likelihood_max_dist: 2.5
min_particles: 500
max_particles: 5000
kld_err: 0.01
kld_z: 0.99
update_min_d: 0.2
update_min_a: 0.5
resample_interval: 1
recovery_alpha_slow: 0.001
recovery_alpha_fast: 0.1
# accepted and ignored
use_map_topic: false
transform_tolerance: 0.1
gui_publish_rate: 2.0
odom_frame_id: robot_odom
base_frame_id: robot_base_footprint
global_frame_id: robot_map
