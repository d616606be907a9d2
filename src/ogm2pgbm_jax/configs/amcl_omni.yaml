# AMCL with nav2's defaults and nav2's omnidirectional motion model (holonomic robots).
# nav2_amcl::OmniMotionModel is the "omni-corrected" model: standard deviations from the
# square root of the alpha terms.  Everything else keeps nav2's default (60 beams, 500..2000
# particles, likelihood field to 2 m, update every 0.25 m / 0.2 rad).  `localize --global`
# picks it for a holonomic robot: on the simulator's empty office (tuning world seeds 1-2,
# 10 seeds each) it converged in 20 of 20 runs, amcl_recovery in 12 of 20; on held-out world
# seeds 5000-5001 in 20 of 20 (empty, 8.3 cm) and 20 of 20 (reality, 17.2 cm).
# Use: localize --method amcl --global --config amcl_omni
amcl:
  ros__parameters:
    robot_model_type: nav2_amcl::OmniMotionModel
