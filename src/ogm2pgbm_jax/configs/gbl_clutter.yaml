# Graph-based localizer settings for buildings that no longer match their BIM.
# Furniture, clutter, moved walls, people: the simulator's reality / disaster worlds.  Since
# issue 7 the defaults (configs/gbl.yaml) already carry the local map, the tight odometry
# model and 0.2 m nodes that these worlds need; this file spells out the clutter-relevant
# ones for reference.  Measured (30 starts, 120 s, paper's office): reality 3.48 / 3.51 cm,
# disaster 2.45 / 2.54 cm.
# Use: localize --method gbl --gbl-config gbl_clutter
local_map: true
local_map_cells: 256
local_map_blur: 1.0
local_map_p: 0.6
node_distance: 0.20
odom_sigma_xy: [0.005, 0.03]
odom_sigma_yaw: [0.002, 0.03]
