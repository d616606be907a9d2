"""The IFC -> OGM defaults that the command line shows in its help: plain constants, no
imports, so ``ogm2pgbm-jax ifc2ogm --help`` stays fast."""

from __future__ import annotations

#: Classes whose elements are obstacles where the cutting plane crosses them.  The issue's
#: permanent structure (walls, columns, curtain walls, stairs, railings, proxies) plus slabs
#: and ramps: a slab or ramp cut at LiDAR height is a solid obstacle for the sensor (the
#: front of a raised floor, a ramp seen from below it), and a floor itself is never cut.
DEFAULT_OBSTACLE_CLASSES: tuple[str, ...] = (
    "IfcWall",
    "IfcColumn",
    "IfcCurtainWall",
    "IfcStair",
    "IfcStairFlight",
    "IfcRailing",
    "IfcBuildingElementProxy",
    "IfcSlab",
    "IfcRamp",
    "IfcRampFlight",
)

#: Classes never in the obstacle layer unless included explicitly (also when they are parts of
#: an obstacle aggregate, e.g. a door in a curtain wall).
DEFAULT_EXCLUDED_CLASSES: tuple[str, ...] = (
    "IfcDoor",
    "IfcWindow",
    "IfcSpace",
    "IfcOpeningElement",
    "IfcFurnishingElement",
    "IfcVirtualElement",
    "IfcAnnotation",
    "IfcSite",
)

#: IfcOpenShell's geometry kernel: CGAL's simple kernel for what it supports (extrusions,
#: faceted breps, ...), Open CASCADE for the rest.  With opening booleans off, this hybrid
#: gives the same elements 3-5x faster than Open CASCADE alone (benchmarks/bench_ifc.py).
GEOMETRY_LIBRARY = "hybrid-cgal-simple-opencascade"
GEOMETRY_LIBRARIES = ("hybrid-cgal-simple-opencascade", "opencascade", "cgal")

#: Default cut height above each storey's floor, metres: the scan plane of the simulated
#: robot's LiDAR (a Hokuyo UST-10LX on top of the Robotnik SUMMIT-XL base, whose body is about
#: 0.4 m tall), taken as 0.35 m.  This is the project's value, not a datum of the paper; the
#: simulator should use the same one.  It lies off the usual 0.1 m grid of modelled sills and
#: parapets (IfcOpenHouse's window sills are at 0.40 m), so a cut rarely grazes a face.
LIDAR_HEIGHT = 0.35
