# GMCL with the paper's settings (all three GMCL filters on, no recovery).
# AMCL's settings with 500..2000 particles, 10 auxiliary particles, crossover 0.5, mutation
# 0.1, energy map 0.2 m, energy threshold 0.05 (REFERENCE section 2, the reference
# implementation's gmcl_omni.launch).  GMCL's ROS 1 parameter names, read unchanged.  The
# paper comparison reads this file; `localize` picks it for a holonomic robot's tracking.
# Use: localize --method gmcl --config gmcl_paper  |  og.gmcl("gmcl_paper")
use_optimal_filter: true
use_intelligent_filter: true
use_self_adaptive: true
use_kld_sampling: true
N_aux_particles: 10
crossover_alpha: 0.5
mutation_probability: 0.1
energy_map_resolution_x: 0.2
energy_map_resolution_y: 0.2
energy_threshold_value: 0.05
publish_ser: false
odom_model_type: omni
odom_alpha1: 0.2
odom_alpha2: 0.2
odom_alpha3: 0.8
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
max_particles: 2000
kld_err: 0.01
kld_z: 0.99
update_min_d: 0.2
update_min_a: 0.5
resample_interval: 1
recovery_alpha_slow: 0.0
recovery_alpha_fast: 0.0
selective_resampling: false
transform_tolerance: 0.1
gui_publish_rate: 2.0
