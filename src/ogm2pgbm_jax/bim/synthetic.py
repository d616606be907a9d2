"""The built-in synthetic building: a split-level office written as IFC4 with ``ifcopenshell.api``.

The package's default building and the fixture of its tests, so that nothing needs an external
file.  A 44 m x 14 m office on a slope, in two storeys whose footprints do not overlap:

* **Ground floor** (elevation 0.0 m), the west wing ``x in [0, 20]``: a corridor along the
  wing (``y in [6.1, 7.9]``) and eight rooms of several sizes, one with two columns; a main
  entrance on the west side; windows with sills at 0.9 m and two floor-to-ceiling windows
  (cut at LiDAR height);
* a **ramp passage** ``x in [20, 30]``: a ramp rising 0.8 m over 10 m (8 %, 4.6 deg) between
  the two floor levels, with side walls that stand on the ramp and follow its slope;
* **Upper level** (elevation 0.8 m), the east wing ``x in [30, 44]`` on higher ground behind a
  retaining wall: a corridor and five rooms, an east exit.

Walls have four thicknesses (0.3 m exterior, 0.2 / 0.15 / 0.1 m partitions); every room has a
door and an ``IfcSpace``; doors and windows fill ``IfcOpeningElement`` voids.  The plan the file
is built from is :func:`synthetic_office_plan` (plain numbers), which tests use as the
independent expectation.  The output is deterministic: GlobalIds are derived from the element
order and the header time stamp is fixed, so the same arguments give the same bytes.
"""

from __future__ import annotations

import dataclasses
import os
import uuid
from pathlib import Path

import numpy as np

from .._fileio import write_text_atomic
from ..errors import ParameterError

_GUID_NAMESPACE = uuid.UUID("6f1c2a52-6a7e-4e8e-9d0c-0a9f3c1b5e21")


@dataclasses.dataclass(frozen=True)
class Opening:
    """A door or window in a wall: from ``s0`` to ``s1`` along the wall (metres from the wall's
    start point), from ``z0`` to ``z1`` above the storey's floor."""

    kind: str  # "door" or "window"
    s0: float
    s1: float
    z0: float
    z1: float
    name: str = ""


@dataclasses.dataclass(frozen=True)
class Wall:
    """An axis-aligned wall: the box ``x0..x1`` x ``y0..y1``, ``z0..z1`` (world metres).

    ``slope`` (dz/dx) shears the wall along x: bottom and top rise by ``slope * (x - x0)``
    (the side walls of the ramp).  Openings are measured along the wall's long axis from its
    low end.
    """

    name: str
    storey: int
    x0: float
    y0: float
    x1: float
    y1: float
    z0: float
    z1: float
    openings: tuple[Opening, ...] = ()
    slope: float = 0.0
    ifc_class: str = "IfcWall"

    @property
    def along_x(self) -> bool:
        return (self.x1 - self.x0) >= (self.y1 - self.y0)

    @property
    def thickness(self) -> float:
        return min(self.x1 - self.x0, self.y1 - self.y0)


@dataclasses.dataclass(frozen=True)
class Room:
    """A room (an ``IfcSpace``): rectangle in world metres, storey index, height."""

    name: str
    storey: int
    x0: float
    y0: float
    x1: float
    y1: float
    height: float
    slope: float = 0.0


@dataclasses.dataclass(frozen=True)
class SyntheticPlan:
    """The design of the synthetic office (world metres, storeys by index).

    Attributes:
        storeys: (name, elevation) per storey.
        walls, rooms: the walls (with their doors and windows) and the rooms.
        columns: (x0, y0, x1, y1, storey) boxes from floor to ceiling.
        slabs: (x0, y0, x1, y1, z_bottom, z_top, storey) floor slabs.
        ramp: (x0, x1, y0, y1, z_low, z_high, z_bottom): the ramp's plan, the heights of its
            surface at x0 and x1 and its flat bottom.
        outline: the building's outer boundary as a polygon (list of (x, y)).
        wall_height: storey height of the walls, metres.
    """

    storeys: tuple[tuple[str, float], ...]
    walls: tuple[Wall, ...]
    rooms: tuple[Room, ...]
    columns: tuple[tuple[float, float, float, float, int], ...]
    slabs: tuple[tuple[float, float, float, float, float, float, int], ...]
    ramp: tuple[float, float, float, float, float, float, float]
    outline: tuple[tuple[float, float], ...]
    wall_height: float

    def ramp_surface(self, x: np.ndarray) -> np.ndarray:
        """z of the ramp's surface at world x (inside the ramp's x range)."""
        x0, x1, _, _, z0, z1, _ = self.ramp
        return z0 + (np.asarray(x, float) - x0) * (z1 - z0) / (x1 - x0)


def synthetic_office_plan() -> SyntheticPlan:
    """The plan of :func:`synthetic_office` (see the module docstring)."""
    H = 3.0  # wall height of both storeys
    E1 = 0.8  # elevation of the upper level
    win = lambda s0, s1, name="": Opening("window", s0, s1, 0.9, 2.1, name)  # noqa: E731
    tall = lambda s0, s1, name="": Opening("window", s0, s1, 0.1, 2.4, name)  # noqa: E731
    door = lambda s0, s1, name="", h=2.1: Opening("door", s0, s1, 0.0, h, name)  # noqa: E731
    walls = [
        # --- ground floor, west wing x 0..20 -------------------------------------------
        Wall("GF exterior south", 0, 0.0, 0.0, 20.0, 0.3, 0.0, H,
             (win(1.0, 3.0), win(5.5, 8.5), win(11.0, 14.0), win(16.0, 19.0))),
        Wall("GF exterior north", 0, 0.0, 13.7, 20.0, 14.0, 0.0, H,
             (tall(1.5, 4.5, "french window N1"), win(6.8, 8.2), win(10.0, 13.0),
              tall(15.0, 19.0, "french window N4"))),
        Wall("GF exterior west", 0, 0.0, 0.3, 0.3, 13.7, 0.0, H,
             (win(1.2, 4.2), door(6.1, 7.3, "main entrance", 2.2), win(9.2, 12.2))),
        Wall("GF exterior east", 0, 19.7, 0.3, 20.0, 13.7, 0.0, H,
             (door(5.9, 7.5, "to the ramp", 2.2),)),
        Wall("GF corridor south", 0, 0.3, 5.9, 19.7, 6.1, 0.0, H,
             (door(1.2, 2.1, "S1"), door(5.7, 6.6, "S2"), door(11.7, 12.6, "S3"),
              door(16.7, 17.6, "S4"))),
        Wall("GF corridor north", 0, 0.3, 7.9, 19.7, 8.1, 0.0, H,
             (door(2.2, 3.1, "N1"), door(6.7, 7.6, "N2"), door(10.7, 11.6, "N3"),
              door(16.2, 17.1, "N4"))),
        Wall("GF partition S1-S2", 0, 3.95, 0.3, 4.05, 5.9, 0.0, H),
        Wall("GF partition S2-S3", 0, 9.925, 0.3, 10.075, 5.9, 0.0, H),
        Wall("GF partition S3-S4", 0, 14.95, 0.3, 15.05, 5.9, 0.0, H),
        Wall("GF partition N1-N2", 0, 5.925, 8.1, 6.075, 13.7, 0.0, H),
        Wall("GF partition N2-N3", 0, 8.95, 8.1, 9.05, 13.7, 0.0, H,
             (door(2.4, 3.3, "N2-N3"),)),
        Wall("GF partition N3-N4", 0, 13.925, 8.1, 14.075, 13.7, 0.0, H),
        # --- ramp passage x 20..30: side walls standing on the ramp ---------------------
        Wall("ramp side south", 0, 20.0, 5.8, 30.0, 6.0, 0.0, 2.8, slope=0.08),
        Wall("ramp side north", 0, 20.0, 8.0, 30.0, 8.2, 0.0, 2.8, slope=0.08),
        Wall("retaining wall", 0, 30.0, 0.0, 30.3, 14.0, 0.0, 0.55),
        # --- upper level, east wing x 30..44 ---------------------------------------------
        Wall("UL exterior south", 1, 30.0, 0.0, 44.0, 0.3, E1, E1 + H,
             (win(2.0, 5.0), win(9.0, 12.0))),
        Wall("UL exterior north", 1, 30.0, 13.7, 44.0, 14.0, E1, E1 + H,
             (win(1.0, 3.5), win(5.5, 8.5), win(10.5, 13.0))),
        Wall("UL exterior west", 1, 30.0, 0.3, 30.3, 13.7, E1, E1 + H,
             (door(5.9, 7.5, "from the ramp", 2.2),)),
        Wall("UL exterior east", 1, 43.7, 0.3, 44.0, 13.7, E1, E1 + H,
             (tall(1.7, 3.7, "french window E-S2"), door(6.1, 7.3, "east exit", 2.2))),
        Wall("UL corridor south", 1, 30.3, 5.925, 43.7, 6.075, E1, E1 + H,
             (door(2.7, 3.6, "E-S1"), door(9.7, 10.6, "E-S2"))),
        Wall("UL corridor north", 1, 30.3, 7.925, 43.7, 8.075, E1, E1 + H,
             (door(1.2, 2.1, "E-N1"), door(6.2, 7.1, "E-N2"), door(10.7, 11.6, "E-N3"))),
        Wall("UL partition S1-S2", 1, 36.9, 0.3, 37.1, 5.925, E1, E1 + H),
        Wall("UL partition N1-N2", 1, 34.45, 8.075, 34.55, 13.7, E1, E1 + H),
        Wall("UL partition N2-N3", 1, 39.45, 8.075, 39.55, 13.7, E1, E1 + H),
    ]
    rooms = [
        Room("S1 office", 0, 0.3, 0.3, 3.95, 5.9, H),
        Room("S2 open office", 0, 4.05, 0.3, 9.925, 5.9, H),
        Room("S3 office", 0, 10.075, 0.3, 14.95, 5.9, H),
        Room("S4 office", 0, 15.05, 0.3, 19.7, 5.9, H),
        Room("N1 meeting", 0, 0.3, 8.1, 5.925, 13.7, H),
        Room("N2 copy room", 0, 6.075, 8.1, 8.95, 13.7, H),
        Room("N3 office", 0, 9.05, 8.1, 13.925, 13.7, H),
        Room("N4 kitchen", 0, 14.075, 8.1, 19.7, 13.7, H),
        Room("GF corridor", 0, 0.3, 6.1, 19.7, 7.9, H),
        Room("ramp passage", 0, 20.0, 6.0, 30.0, 8.0, 2.8, slope=0.08),
        Room("E-S1 office", 1, 30.3, 0.3, 36.9, 5.925, H),
        Room("E-S2 lab", 1, 37.1, 0.3, 43.7, 5.925, H),
        Room("E-N1 office", 1, 30.3, 8.075, 34.45, 13.7, H),
        Room("E-N2 office", 1, 34.55, 8.075, 39.45, 13.7, H),
        Room("E-N3 store", 1, 39.55, 8.075, 43.7, 13.7, H),
        Room("UL corridor", 1, 30.3, 6.075, 43.7, 7.925, H),
    ]
    columns = ((5.85, 2.95, 6.15, 3.25, 0), (7.85, 2.95, 8.15, 3.25, 0))
    slabs = ((0.0, 0.0, 20.0, 14.0, -0.25, 0.0, 0), (30.0, 0.0, 44.0, 14.0, 0.55, E1, 1))
    ramp = (20.0, 30.0, 5.8, 8.2, 0.0, E1, -0.25)
    outline = ((0.0, 0.0), (20.0, 0.0), (20.0, 5.8), (30.0, 5.8), (30.0, 0.0), (44.0, 0.0),
               (44.0, 14.0), (30.0, 14.0), (30.0, 8.2), (20.0, 8.2), (20.0, 14.0), (0.0, 14.0))
    return SyntheticPlan((("Ground floor", 0.0), ("Upper level", E1)), tuple(walls),
                         tuple(rooms), columns, slabs, ramp, outline, H)


# --------------------------------------------------------------------------------------
# Writing the IFC
# --------------------------------------------------------------------------------------
def _box(x0: float, y0: float, x1: float, y1: float, z0: float, z1: float,
         slope: float = 0.0) -> tuple[list[list[float]], list[list[int]]]:
    """Vertices and outward quad faces of a box, optionally sheared along x by ``slope``."""
    def z(x: float, base: float) -> float:
        return base + slope * (x - x0)

    v = [[x0, y0, z(x0, z0)], [x1, y0, z(x1, z0)], [x1, y1, z(x1, z0)], [x0, y1, z(x0, z0)],
         [x0, y0, z(x0, z1)], [x1, y0, z(x1, z1)], [x1, y1, z(x1, z1)], [x0, y1, z(x0, z1)]]
    f = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    return v, f


def _sort_sets(f) -> None:
    """Put the entity members of every unordered (SET) attribute in STEP-id order."""
    import ifcopenshell
    import ifcopenshell.ifcopenshell_wrapper as w

    entity_instance = ifcopenshell.entity_instance

    schema = w.schema_by_name(f.schema)
    sets: dict[str, list[str]] = {}
    for ent in f:
        cls = ent.is_a()
        if cls not in sets:
            sets[cls] = []
            for a in schema.declaration_by_name(cls).all_attributes():
                agg = a.type_of_attribute().as_aggregation_type()
                if agg is not None and agg.type_of_aggregation_string() == "set":
                    sets[cls].append(a.name())
        for name in sets[cls]:
            members = getattr(ent, name)
            if isinstance(members, tuple) and len(members) > 1 and all(
                    isinstance(m, entity_instance) for m in members):
                setattr(ent, name, sorted(members, key=lambda e: e.id()))


def synthetic_office(path: str | os.PathLike, *, length_unit: str = "m") -> Path:
    """Write the synthetic split-level office (see the module docstring) as an IFC4 file.

    Args:
        path: the ``.ifc`` file to write (atomically; folders are created).
        length_unit: ``"m"`` or ``"mm"``, the model's length unit (the geometry is the same).

    Returns:
        The path written.
    """
    import ifcopenshell
    import ifcopenshell.api.aggregate
    import ifcopenshell.api.context
    import ifcopenshell.api.feature
    import ifcopenshell.api.geometry
    import ifcopenshell.api.root
    import ifcopenshell.api.spatial
    import ifcopenshell.api.unit
    import ifcopenshell.guid

    if length_unit not in ("m", "mm"):
        raise ParameterError(f"length_unit must be 'm' or 'mm', got {length_unit!r}")
    path = Path(path)
    api = ifcopenshell.api
    plan = synthetic_office_plan()
    to_unit = 1000.0 if length_unit == "mm" else 1.0  # model units per metre
    f = ifcopenshell.file(schema="IFC4")
    project = api.root.create_entity(f, ifc_class="IfcProject",
                                     name="ogm2pgbm_jax synthetic office")
    if length_unit == "m":
        length = api.unit.add_si_unit(f, unit_type="LENGTHUNIT")
    else:
        length = api.unit.add_si_unit(f, unit_type="LENGTHUNIT", prefix="MILLI")
    api.unit.assign_unit(f, units=[length, api.unit.add_si_unit(f, unit_type="AREAUNIT"),
                                   api.unit.add_si_unit(f, unit_type="VOLUMEUNIT"),
                                   api.unit.add_si_unit(f, unit_type="PLANEANGLEUNIT")])
    model_ctx = api.context.add_context(f, context_type="Model")
    body = api.context.add_context(f, context_type="Model", context_identifier="Body",
                                   target_view="MODEL_VIEW", parent=model_ctx)
    site = api.root.create_entity(f, ifc_class="IfcSite", name="Hillside site")
    api.aggregate.assign_object(f, products=[site], relating_object=project)
    building = api.root.create_entity(f, ifc_class="IfcBuilding", name="Synthetic office")
    api.aggregate.assign_object(f, products=[building], relating_object=site)
    for ent in (site, building):
        api.geometry.edit_object_placement(f, product=ent, matrix=np.eye(4))
    storeys = []
    for name, elevation in plan.storeys:
        st = api.root.create_entity(f, ifc_class="IfcBuildingStorey", name=name)
        st.Elevation = elevation * to_unit
        m = np.eye(4)
        m[2, 3] = elevation
        api.geometry.edit_object_placement(f, product=st, matrix=m)
        api.aggregate.assign_object(f, products=[st], relating_object=building)
        storeys.append(st)

    def place(ent, x: float, y: float, z: float, along_x: bool = True) -> None:
        m = np.eye(4)
        if not along_x:  # local x along world +y, local y along world -x
            m[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
        m[:3, 3] = [x, y, z]
        api.geometry.edit_object_placement(f, product=ent, matrix=m)

    def mesh(ent, v, faces) -> None:
        rep = api.geometry.add_mesh_representation(f, context=body, vertices=[v], faces=[faces])
        api.geometry.assign_representation(f, product=ent, representation=rep)

    def contain(ent, storey: int) -> None:
        api.spatial.assign_container(f, products=[ent], relating_structure=storeys[storey])

    for w in plan.walls:
        wall = api.root.create_entity(f, ifc_class=w.ifc_class, name=w.name)
        elev = plan.storeys[w.storey][1]
        length = (w.x1 - w.x0) if w.along_x else (w.y1 - w.y0)
        t = w.thickness
        if w.slope:
            place(wall, 0.0, 0.0, elev)
            v, faces = _box(w.x0, w.y0, w.x1, w.y1, w.z0 - elev, w.z1 - elev, w.slope)
            mesh(wall, v, faces)
        else:
            # Local frame: origin at the wall's low end on its centre line, x along the wall.
            if w.along_x:
                place(wall, w.x0, (w.y0 + w.y1) / 2, w.z0)
            else:
                place(wall, (w.x0 + w.x1) / 2, w.y0, w.z0, along_x=False)
            rep = api.geometry.add_wall_representation(f, context=body, length=length,
                                                       height=w.z1 - w.z0, thickness=t,
                                                       offset=-t / 2)
            api.geometry.assign_representation(f, product=wall, representation=rep)
        contain(wall, w.storey)
        for op in w.openings:
            opening = api.root.create_entity(f, ifc_class="IfcOpeningElement",
                                             name=f"{w.name} {op.kind} {op.name}".strip())
            depth = t + 0.2  # through the wall and beyond both faces
            if w.along_x:
                place(opening, w.x0 + op.s0, (w.y0 + w.y1) / 2, w.z0 + op.z0)
            else:
                place(opening, (w.x0 + w.x1) / 2, w.y0 + op.s0, w.z0 + op.z0, along_x=False)
            rep = api.geometry.add_wall_representation(f, context=body, length=op.s1 - op.s0,
                                                       height=op.z1 - op.z0, thickness=depth,
                                                       offset=-depth / 2)
            api.geometry.assign_representation(f, product=opening, representation=rep)
            api.feature.add_feature(f, feature=opening, element=wall)
            cls = "IfcDoor" if op.kind == "door" else "IfcWindow"
            filler = api.root.create_entity(f, ifc_class=cls, name=op.name or f"{w.name} {cls}")
            width, height = op.s1 - op.s0, op.z1 - op.z0
            # The door / window geometry is 0.1 m deep from its placement: centre it in the wall.
            if w.along_x:
                place(filler, w.x0 + op.s0, (w.y0 + w.y1) / 2 - 0.05, w.z0 + op.z0)
            else:
                place(filler, (w.x0 + w.x1) / 2 + 0.05, w.y0 + op.s0, w.z0 + op.z0,
                      along_x=False)
            filler.OverallWidth, filler.OverallHeight = width * to_unit, height * to_unit
            if op.kind == "door":
                rep = api.geometry.add_door_representation(
                    f, context=body, overall_width=width * to_unit, overall_height=height * to_unit)
            else:
                rep = api.geometry.add_window_representation(
                    f, context=body, overall_width=width * to_unit, overall_height=height * to_unit)
            api.geometry.assign_representation(f, product=filler, representation=rep)
            api.feature.add_filling(f, opening=opening, element=filler)
            contain(filler, w.storey)

    for x0, y0, x1, y1, s in plan.columns:
        col = api.root.create_entity(f, ifc_class="IfcColumn", name=f"column {x0:g} {y0:g}")
        place(col, 0.0, 0.0, plan.storeys[s][1])
        mesh(col, *_box(x0, y0, x1, y1, 0.0, plan.wall_height))
        contain(col, s)
    for x0, y0, x1, y1, zb, zt, s in plan.slabs:
        slab = api.root.create_entity(f, ifc_class="IfcSlab", predefined_type="FLOOR",
                                      name=f"floor slab {plan.storeys[s][0]}")
        place(slab, x0, y0, zb)
        rep = api.geometry.add_slab_representation(
            f, context=body, depth=zt - zb,
            polyline=[(0.0, 0.0), (x1 - x0, 0.0), (x1 - x0, y1 - y0), (0.0, y1 - y0)])
        api.geometry.assign_representation(f, product=slab, representation=rep)
        contain(slab, s)
    # The ramp: an IfcRamp aggregating one flight, a prism whose top rises along x.
    rx0, rx1, ry0, ry1, rz0, rz1, rzb = plan.ramp
    ramp = api.root.create_entity(f, ifc_class="IfcRamp", predefined_type="STRAIGHT_RUN_RAMP",
                                  name="ramp between the floor levels")
    place(ramp, 0.0, 0.0, 0.0)
    contain(ramp, 0)
    flight = api.root.create_entity(f, ifc_class="IfcRampFlight", predefined_type="STRAIGHT",
                                    name="ramp flight")
    place(flight, 0.0, 0.0, 0.0)
    v = [[rx0, ry0, rzb], [rx1, ry0, rzb], [rx1, ry1, rzb], [rx0, ry1, rzb],
         [rx0, ry0, rz0], [rx1, ry0, rz1], [rx1, ry1, rz1], [rx0, ry1, rz0]]
    mesh(flight, v, [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6],
                     [3, 0, 4, 7]])
    api.aggregate.assign_object(f, products=[flight], relating_object=ramp)
    for room in plan.rooms:
        space = api.root.create_entity(f, ifc_class="IfcSpace", predefined_type="INTERNAL",
                                       name=room.name)
        elev = plan.storeys[room.storey][1]
        place(space, 0.0, 0.0, elev)
        z0 = 0.0
        if room.slope:
            z0 = float(plan.ramp_surface(room.x0)) - elev
        mesh(space, *_box(room.x0, room.y0, room.x1, room.y1, z0, z0 + room.height,
                          room.slope))
        api.aggregate.assign_object(f, products=[space], relating_object=storeys[room.storey])

    # Deterministic output: the members of every SET attribute in id order (the API keeps
    # some in Python sets), GlobalIds from the element order, a fixed time stamp.
    _sort_sets(f)
    for ent in sorted(f.by_type("IfcRoot"), key=lambda e: e.id()):
        ent.GlobalId = ifcopenshell.guid.compress(
            uuid.uuid5(_GUID_NAMESPACE, f"{ent.id()}:{ent.is_a()}").hex)
    f.header.file_name.name = path.name
    f.header.file_name.time_stamp = "2024-01-01T00:00:00"
    write_text_atomic(path, f.to_string())
    return path
