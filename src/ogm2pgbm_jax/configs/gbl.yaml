# Graph-based localizer defaults (ogm2pgbm_jax.gbl.GBLConfig), spelled out.
# Metres, radians unless a name says otherwise.
# Use: localize --method gbl --gbl-config gbl  |  og.gbl.load_config("gbl")
window: 10              # nodes in the sliding window
points: 360             # scan points per node (evenly subsampled beams)
surface_sampling: 0.0   # points evenly spaced by beam (0) or along the seen surface (1): a near
                        # line of debris then cannot outweigh the walls behind it
node_distance: 0.20     # motion filter for new nodes (the window spans ~2 m of path)
node_angle_deg: 6.0
sigma_p: 0.2            # scan residual (1 - p) / sigma_p on the PGBM's probability
sigma_d: 0.05           # ... or d / sigma_d on the distance field (mode distance)
loss: huber             # l2, huber, cauchy, geman_mcclure (on the scan residuals)
loss_scale: 1.0
robust_odometry: false  # the robust loss also on the odometry / prior factors
odom_sigma_xy: [0.005, 0.03]    # a + b * distance (wheel odometry is good over a window)
odom_sigma_yaw: [0.002, 0.03]   # a + b * |turn|
odom_sigma_yaw_per_m: 0.0      # ... + c * distance (real odometry drifts with distance)
prior_sigma: [0.05, 0.05, 0.02] # on the oldest node, carried over
lm_iterations: 8
lm_tol: 1.0e-6
init_sigma: [0.3, 0.3, 0.2]     # prior on the first node (the start's uncertainty)
init_search_xy: 0.45            # wide correlative search at the start / hand-off
init_search_yaw_deg: 15.0
covariance: true        # Laplace covariance of the newest node
local_map: true         # the window's older scans as a local map (clutter the BIM lacks)
local_map_cells: 256
local_map_blur: 1.0
local_map_min_nodes: 3  # a cell enters when this many window nodes saw it (not people walking by)
local_map_p: 0.6        # below the map's walls: where the prior map explains a point it wins
csm: true               # correlative refinement of each new node's prediction
csm_xy: 0.15
csm_xy_step: 0.05
csm_yaw_deg: 4.0
csm_yaw_step_deg: 1.0
csm_points: 120
csm_refine: true
relocalize: true        # failure detection and global search
fail_ratio: 0.7
fail_nodes: 3
score_memory: 0.9
reloc_xy: 0.3
reloc_yaw_deg: 10.0
reloc_points: 90
reloc_top: 32
handoff_check: 1.5      # gmcl+gbl: start at the global search's pose when it explains the
                        # newest reloc_window nodes 1.5x better than the handed-off pose
reloc_check: 1.3        # after an alarm, the global pose is a candidate when it explains the
                        # newest reloc_window nodes 1.3x better than the tracked pose
reloc_window: 6         # ... both scored on the newest 6 nodes (scans placed by the odometry)
reloc_same_xy: 0.5      # a global pose this close to the tracked one is the tracked one
reloc_same_yaw_deg: 15.0
hypotheses: 1           # an alarm (or the global check) starts a candidate at each of the
                        # global search's best separate places (each explaining the newest
                        # nodes reloc_check x better than the tracked pose); side by side,
                        # only the best may win; 1: one candidate
verify_nodes: 15        # a candidate is tracked beside the tracked pose for 15 nodes and wins
verify_check: 1.6       # only with a mean score 1.6x higher
init_check: 1.0         # the wide start search's pose replaces the given start when it explains
                        # the first verify_nodes nodes better
verify_fail: 0.5        # ... and the tracked pose to fail at half of the verification nodes
verify_lost: 1.3        # ... or with a mean score only 1.3x higher when the tracked pose
                        # failed at every verification node (lost: a kidnapping); 0: never
verify_early: 2.0       # ... or already after verify_early_nodes nodes at 2x (a global
verify_early_nodes: 5   # check's candidate too); a candidate from elsewhere no better than
                        # verify_lost (or 1) by then is dropped; 0: neither
verify_recent: 0.7      # whatever the rule, a candidate wins only while an exponential average
                        # (this memory per node) of its score minus the tracked pose's is
                        # positive: it still explains the newest nodes better; 0: off
offer_check: 0.0        # gmcl+gbl: after the hand-off GMCL's confident pose at another place is a
                        # candidate that wins with a mean score this many times higher; 0: no
                        # offers (a confidently wrong GMCL in disaster pulls the GBL away);
                        # gbl_logs: 1.3
drift_check: 1.25       # every drift_every nodes, a pose around the tracked one (x, y within
drift_every: 5          # drift_xy, yaw within drift_yaw_deg) that explains the newest
drift_xy: 0.8           # reloc_window nodes 1.25x better is a candidate: the score memory
drift_xy_step: 0.1      # follows a slow slide down in debris, so the failure test alone
drift_yaw_deg: 8.0      # never fires; 0: no drift check
drift_yaw_step_deg: 2.0
drift_points: 60        # points per node scoring the grid (max-filtered map)
drift_verify: 1.2       # the moved window wins with a mean score 1.2x higher
drift_verify_nodes: 15  # ... over this many nodes
drift_early: 0.0        # > 0: ... or already after drift_early_nodes nodes with a mean score
drift_early_nodes: 5    # drift_early x higher; one no better by then is dropped; 0: neither
global_check: 1.5       # every global_every nodes the global search runs without an alarm;
global_every: 25        # its pose, another place that explains the newest reloc_window
                        # nodes 1.5x better than the tracked pose, is a candidate verified
                        # like a relocalization (verify_check) but without the failure
                        # requirement: a wrong hand-off, a kidnapping the score memory got
                        # used to; 0: no global check
free_space: 2.0         # free-space check: a beam cannot pass through a wall, so where two
free_space_tol: 0.3     # poses compete a score is multiplied by 1 - 2 x the share of beams
                        # that cross an occupancy-grid obstacle more than 0.3 m before their
                        # ends; needs the grid (run_gbl(..., grid=)); 0: off
drift_peaks: 8          # the drift check ranks its grid's 8 best separate peaks this way
free_space_near: false  # only a candidate from elsewhere (relocalization, global and hand-off
                        # checks) is held back by it; true: the near poses (drift check, start)
                        # too (with drift_early 1.5: disaster 91.7 -> 95 %, reality 100 -> 95 %
                        # on world seeds 4000-4019; README)
