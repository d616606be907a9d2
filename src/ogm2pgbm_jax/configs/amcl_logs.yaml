# AMCL for real logs: a differential robot whose scans come far apart (CARMEN logs).
# nav2's defaults inject motion noise of sqrt(0.2) = 45 % of every step; with scans 0.5-1 m
# and 20-30 deg apart (the Intel and ACES logs) that is 26 deg of heading noise per scan and
# the filter slides off the map.  These alphas are 4x the variances of wheel odometry with
# 5 % / 5 % / 1.8 deg-per-metre errors (ogm2pgbm_jax.sim.odometry), the rest nav2's defaults
# plus recovery.  Chosen on the Intel log only; measured on ACES (held out): see the README.
# `localize` picks it for a differential robot.
# Use: localize --method amcl --config amcl_logs
amcl:
  ros__parameters:
    robot_model_type: nav2_amcl::DifferentialMotionModel
    alpha1: 0.01
    alpha2: 0.005
    alpha3: 0.01
    alpha4: 0.001
    laser_model_type: likelihood_field
    max_beams: 60
    laser_likelihood_max_dist: 2.0
    min_particles: 500
    max_particles: 5000
    update_min_d: 0.2
    update_min_a: 0.2
    recovery_alpha_slow: 0.001
    recovery_alpha_fast: 0.1
