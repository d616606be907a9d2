# GMCL for real logs: a differential robot whose scans come far apart (CARMEN logs).
# GMCL's three filters (optimal, intelligent, self-adaptive) and recovery as in
# gmcl_recovery, with the differential odometry model and the alphas of amcl_logs (4x the
# variances of wheel odometry with 5 % / 5 % / 1.8 deg-per-metre errors): the paper's legacy
# omni model (sigma = alpha * d^2) cannot follow such odometry at 1 m between scans.  Chosen
# on the Intel log only; measured on ACES (held out): see the README.  `localize` picks it
# for a differential robot, and it is the GMCL of gmcl+gbl there.
# Use: localize --method gmcl --config gmcl_logs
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
odom_model_type: diff-corrected
odom_alpha1: 0.01
odom_alpha2: 0.005
odom_alpha3: 0.01
odom_alpha4: 0.001
laser_model_type: likelihood_field
laser_max_beams: 60
laser_likelihood_max_dist: 2.0
min_particles: 500
max_particles: 2000
update_min_d: 0.2
update_min_a: 0.2
recovery_alpha_slow: 0.001
recovery_alpha_fast: 0.1
