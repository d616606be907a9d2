# Graph-based localizer for buildings that no longer match their BIM (furniture, clutter,
# moved walls: the simulator's reality / disaster worlds): configs/gbl.yaml's defaults plus the
# local map of the window's own scans.  Measured on the six office sequences (30 starts):
# reality 4.3 / 4.5 cm, disaster without humans 8.3 cm median; in disaster with humans and on
# the built-in office drive it can lose track (see the issue 7 report), so it is off by default.
local_map: true
local_map_cells: 256
local_map_blur: 1.0
local_map_p: 0.9
