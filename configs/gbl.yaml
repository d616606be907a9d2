# Graph-based localizer (ogm2pgbm_jax.gbl.GBLConfig): the defaults, spelled out.
# Metres, radians unless a name says otherwise.  Use: --gbl-config configs/gbl.yaml
window: 10              # nodes in the sliding window
points: 360             # scan points per node (evenly subsampled beams)
node_distance: 0.10     # motion filter for new nodes
node_angle_deg: 3.0
sigma_p: 0.2            # scan residual (1 - p) / sigma_p on the PGBM's probability
loss: huber             # l2, huber, cauchy, geman_mcclure
loss_scale: 1.0
odom_sigma_xy: [0.02, 0.10]     # a + b * distance
odom_sigma_yaw: [0.01, 0.10]    # a + b * |turn|
prior_sigma: [0.05, 0.05, 0.02] # on the oldest node, carried over
lm_iterations: 8
init_sigma: [0.3, 0.3, 0.2]     # prior on the first node (the start's uncertainty)
init_search_xy: 0.45            # wide correlative search at the start / hand-off
init_search_yaw_deg: 15.0
csm: true               # correlative refinement of each new node's prediction
csm_xy: 0.15
csm_xy_step: 0.05
csm_yaw_deg: 4.0
csm_yaw_step_deg: 1.0
local_map: false       # the window's older scans as a local map (configs/gbl_clutter.yaml)
relocalize: true        # failure detection and global search
fail_ratio: 0.7
fail_nodes: 3
