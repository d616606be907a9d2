"""Reading an IFC model: storeys, element roles and one pass of triangulated geometry.

What each element is for comes from its IFC class and the classes of the aggregates it belongs
to (a stair flight of an ``IfcStair``, the mullions of an ``IfcWindow``), with these rules, the
first that matches deciding: a class the user excluded, a class the user included, a default
exclusion (doors, windows, spaces, openings, furniture, virtual elements, annotations), a default
obstacle class (:data:`DEFAULT_OBSTACLE_CLASSES`).  Matching follows IFC inheritance:
``IfcWall`` covers ``IfcWallStandardCase`` and ``IfcWallElementedCase``.

Roles:

* **obstacle**: permanent structure that goes into the obstacle layer where it is cut;
* **space**: an ``IfcSpace`` that is not external (closes the envelope, never an obstacle);
* **floor**: a slab (not a roof slab) or ramp of a storey: its top faces give the storey's
  footprint and, where they are inclined, the regions that are cut parallel to the floor;
* **door** / **window**: only where a door or window does not fill an opening of an element
  that is cut anyway (the opening itself stands for it otherwise, which is exact at the cut
  and saves triangulating the frames);
* **opening**: an ``IfcOpeningElement`` of an obstacle or floor; subtracted in 2D.

Geometry comes from one ``ifcopenshell.geom.iterator`` pass in world coordinates and SI units
(metres, whatever the model's length unit), with IfcOpenShell's own opening subtraction
switched off: the openings are cut like any element and subtracted per host in the plane
(:mod:`.section`), which is exact at the cut and several times faster than the 3D booleans.
Without booleans CGAL's simple kernel handles nearly every element, Open CASCADE the rest
(:data:`GEOMETRY_LIBRARY`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import unicodedata
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..errors import Ogm2PgbmError, ParameterError
from .defaults import (  # noqa: F401 (re-exported)
    DEFAULT_EXCLUDED_CLASSES,
    DEFAULT_OBSTACLE_CLASSES,
    GEOMETRY_LIBRARIES,
    GEOMETRY_LIBRARY,
)

_FLOOR_CLASSES = ("IfcSlab", "IfcRamp", "IfcRampFlight")


class IfcModelError(Ogm2PgbmError, ValueError):
    """The IFC file cannot be used (missing, not IFC, no storeys, unknown storey ...)."""


# --------------------------------------------------------------------------------------
# Opening the file
# --------------------------------------------------------------------------------------
def open_ifc(path: str | os.PathLike):
    """Open an IFC file with IfcOpenShell; one-line :class:`IfcModelError` when it cannot."""
    import ifcopenshell

    path = Path(path)
    if not path.exists():
        raise IfcModelError(f"{path}: file not found")
    if path.is_dir():
        raise IfcModelError(f"{path}: is a folder, expected an IFC file")
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError as exc:
        raise IfcModelError(f"{path}: cannot read ({exc.strerror or exc})") from None
    suffix = path.suffix.lower()
    if suffix not in (".ifczip", ".ifcxml") and not head.lstrip().upper().startswith(
        b"ISO-10303-21"
    ):
        raise IfcModelError(
            f"{path}: not an IFC file (expected an ISO-10303-21 STEP file starting "
            "with 'ISO-10303-21;')"
        )
    step = suffix not in (".ifczip", ".ifcxml")
    if step:
        data = path.read_bytes()
        if not data.rstrip().endswith(b"END-ISO-10303-21;"):
            raise IfcModelError(f"{path}: truncated, not a complete IFC file (it does not end "
                                "with 'END-ISO-10303-21;'): was the copy or download cut short?")
    try:
        model = ifcopenshell.open(str(path))
    except Exception as exc:  # IfcOpenShell raises its own Error, RuntimeError, ...
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise IfcModelError(f"{path}: not a readable IFC file ({first})") from None
    if step:
        _check_complete(path, data, model)
    if model.schema not in ("IFC2X3", "IFC4", "IFC4X3", "IFC4X3_ADD2"):
        raise IfcModelError(f"{path}: IFC schema {model.schema} is not supported "
                            "(IFC2X3, IFC4, IFC4X3)")
    return model


# An entity instance of the STEP file: "#12=IFCWALL(" (references are "#12," or "#12)").
_INSTANCE = re.compile(rb"#(\d+)\s*=\s*[A-Za-z]")


def _check_complete(path: Path, data: bytes, model) -> None:
    """IfcOpenShell stops reading at a syntax error and keeps what came before, silently:
    compare the entity instances of the file with the ones it read."""
    found = _INSTANCE.findall(data)
    read = len(model.entity_names())
    if read >= len(found):
        return
    have = {e.id() for e in model}
    last = None  # the last entity, in file order, that it read
    for match in _INSTANCE.finditer(data):
        if int(match.group(1)) not in have:
            break
        last = match
    where = last if last is not None else match
    line = data.count(b"\n", 0, where.start()) + 1
    raise IfcModelError(
        f"{path}: IfcOpenShell read {read} of the file's {len(found)} entities and stopped "
        f"at line {line} (#{where.group(1).decode()}) or just after it: a syntax error there, "
        "or the file is damaged")


def unit_scale(model) -> float:
    """Metres per length unit of the model (0.001 for a millimetre model)."""
    import ifcopenshell.util.unit

    return float(ifcopenshell.util.unit.calculate_unit_scale(model))


# --------------------------------------------------------------------------------------
# Storeys
# --------------------------------------------------------------------------------------
def slugify(text: str) -> str:
    """File-name slug: ASCII lower case, runs of other characters become one '-'."""
    ascii_ = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    return re.sub(r"[^a-z0-9]+", "-", ascii_.lower()).strip("-")


@dataclasses.dataclass(frozen=True)
class Storey:
    """One ``IfcBuildingStorey``.

    Attributes:
        index: position in elevation order.
        entity_id: STEP id in the file.
        guid: GlobalId.
        name: ``Name``, else ``LongName``, else ``storey <index>``.
        slug: unique file-name stem of its map.
        elevation: world z of the storey's placement (its floor level), metres.
        height: distance to the next storey above; for the top storey the height of its
            elements above the elevation (inf when it has none), metres.
        anchor_xy: world XY of the storey's placement, metres.
    """

    index: int
    entity_id: int
    guid: str
    name: str
    slug: str
    elevation: float
    height: float
    anchor_xy: tuple[float, float]


_RESERVED_SLUGS = {"merged", "storeys"}


def read_storeys(model, scale: float) -> list[tuple[object, float, tuple[float, float]]]:
    """``(entity, elevation_m, anchor_xy_m)`` of every storey, sorted by elevation, then id."""
    import ifcopenshell.util.placement

    out = []
    for st in model.by_type("IfcBuildingStorey"):
        z = None
        xy = (0.0, 0.0)
        if getattr(st, "ObjectPlacement", None) is not None:
            try:
                m = ifcopenshell.util.placement.get_local_placement(st.ObjectPlacement)
                z = float(m[2, 3]) * scale
                xy = (float(m[0, 3]) * scale, float(m[1, 3]) * scale)
            except Exception:  # a broken placement: fall back on the Elevation attribute
                z = None
        if z is None:
            z = float(st.Elevation) * scale if getattr(st, "Elevation", None) is not None else 0.0
        out.append((st, z, xy))
    out.sort(key=lambda t: (t[1], t[0].id()))
    return out


def make_storeys(entries, top_of: Callable[[int], float | None]) -> list[Storey]:
    """Storey records with unique slugs and heights (see :class:`Storey`)."""
    storeys: list[Storey] = []
    used: set[str] = set(_RESERVED_SLUGS)
    for i, (st, z, xy) in enumerate(entries):
        name = st.Name or getattr(st, "LongName", None) or f"storey {i}"
        base = slugify(str(name)) or f"storey-{i}"
        slug = base
        k = 2
        while slug in used:
            slug = f"{base}-{k}"
            k += 1
        used.add(slug)
        above = [e[1] for e in entries[i + 1:] if e[1] > z + 0.01]
        if above:
            height = min(above) - z
        else:
            top = top_of(st.id())
            height = top - z if top is not None and top > z else math.inf
        storeys.append(Storey(i, st.id(), st.GlobalId, str(name), slug, z, height, xy))
    return storeys


# --------------------------------------------------------------------------------------
# Classes and roles
# --------------------------------------------------------------------------------------
def validate_classes(model, names: Sequence[str], what: str) -> tuple[str, ...]:
    """Check that each name is an IfcProduct class of the model's schema; canonical spelling."""
    import ifcopenshell.ifcopenshell_wrapper as w

    schema = w.schema_by_name(model.schema)
    out = []
    for name in names:
        if not isinstance(name, str) or not name.strip():
            raise ParameterError(f"{what}: expected IFC class names, got {name!r}")
        try:
            decl = schema.declaration_by_name(name.strip())
        except RuntimeError:
            raise ParameterError(
                f"{what}: {name!r} is not an entity of schema {model.schema} "
                "(expected a class such as IfcWall, IfcColumn, IfcFurnishingElement)"
            ) from None
        d = decl
        while d is not None and d.name() != "IfcProduct":
            d = d.supertype()
        if d is None:
            raise ParameterError(f"{what}: {decl.name()} is not a subtype of IfcProduct")
        out.append(decl.name())
    return tuple(dict.fromkeys(out))


@dataclasses.dataclass(frozen=True)
class ClassRules:
    """Which classes are obstacles; user choices beat defaults, exclusions beat inclusions."""

    include: tuple[str, ...] = ()
    exclude: tuple[str, ...] = ()
    obstacle: tuple[str, ...] = DEFAULT_OBSTACLE_CLASSES
    never: tuple[str, ...] = DEFAULT_EXCLUDED_CLASSES

    def is_obstacle(self, chain: Sequence[object]) -> bool:
        def hit(classes: tuple[str, ...]) -> bool:
            return any(e.is_a(c) for e in chain for c in classes)

        if hit(self.exclude):
            return False
        if hit(self.include):
            return True
        if hit(self.never):
            return False
        return hit(self.obstacle)

    @property
    def obstacle_classes(self) -> list[str]:
        return [c for c in dict.fromkeys(self.obstacle + self.include) if c not in self.exclude]


def _aggregate_chain(e) -> list:
    """The element and the aggregates it belongs to, innermost first."""
    chain = [e]
    seen = {e.id()}
    while True:
        parent = None
        for rel in getattr(chain[-1], "Decomposes", None) or ():
            if rel.is_a("IfcRelAggregates"):
                parent = rel.RelatingObject
                break
        if parent is None or parent.id() in seen or parent.is_a("IfcSpatialStructureElement") \
                or parent.is_a("IfcProject"):
            return chain
        chain.append(parent)
        seen.add(parent.id())


def _storey_of(chain: Sequence[object]) -> int | None:
    """STEP id of the storey an element (or its aggregate) belongs to, if any."""
    for e in chain:
        spatial = None
        for rel in getattr(e, "ContainedInStructure", None) or ():
            spatial = rel.RelatingStructure
            break
        if spatial is None:
            for rel in getattr(e, "Decomposes", None) or ():
                if rel.is_a("IfcRelAggregates") and rel.RelatingObject.is_a(
                        "IfcSpatialStructureElement"):
                    spatial = rel.RelatingObject
                    break
        # Walk up spaces (elements contained in a space) to their storey.
        guard = 0
        while spatial is not None and guard < 16:
            if spatial.is_a("IfcBuildingStorey"):
                return spatial.id()
            parent = None
            for rel in getattr(spatial, "Decomposes", None) or ():
                if rel.is_a("IfcRelAggregates"):
                    parent = rel.RelatingObject
            spatial = parent
            guard += 1
    return None


def _is_external_space(space) -> bool:
    kind = getattr(space, "InteriorOrExteriorSpace", None) or getattr(space, "PredefinedType",
                                                                       None)
    if kind == "EXTERNAL":
        return True
    for rel in getattr(space, "IsDefinedBy", None) or ():
        pset = getattr(rel, "RelatingPropertyDefinition", None)
        if pset is None or not pset.is_a("IfcPropertySet") or pset.Name != "Pset_SpaceCommon":
            continue
        for prop in pset.HasProperties or ():
            if prop.Name == "IsExternal" and prop.is_a("IfcPropertySingleValue") \
                    and prop.NominalValue is not None:
                return bool(prop.NominalValue.wrappedValue)
    return False


def _is_roof_slab(chain: Sequence[object]) -> bool:
    if chain[0].is_a("IfcSlab") and getattr(chain[0], "PredefinedType", None) == "ROOF":
        return True
    return any(e.is_a("IfcRoof") for e in chain[1:])


@dataclasses.dataclass
class Element:
    """One element with geometry in the model, as the cutter sees it."""

    index: int
    entity_id: int
    guid: str
    ifc_class: str
    name: str
    storey: int | None  # STEP id of the storey it belongs to
    obstacle: bool = False
    space: bool = False
    floor: bool = False
    door: bool = False  # a door (or part of one) not represented by a filled opening
    window: bool = False
    opening: bool = False
    host: int = -1  # for an opening: the element index of the host it voids
    fill: str = ""  # for an opening: "door", "window" or "" (an empty hole)
    openings: list[int] = dataclasses.field(default_factory=list)  # for a host
    tri_start: int = 0
    tri_end: int = 0


@dataclasses.dataclass
class ModelGeometry:
    """All triangles of the elements that matter, in world metres, one array for the model.

    Attributes:
        verts: (V, 3) float64.
        tris: (T, 3) int64 (element meshes are consecutive, in element order).
        tri_elem: (T,) int32 element index of each triangle.
        tri_zmin, tri_zmax: (T,) z range of each triangle (pre-selection for horizontal cuts).
        elements: the :class:`Element` list (index = position).
    """

    verts: np.ndarray
    tris: np.ndarray
    tri_elem: np.ndarray
    tri_zmin: np.ndarray
    tri_zmax: np.ndarray
    elements: list[Element]

    def element_tris(self, index: int) -> np.ndarray:
        e = self.elements[index]
        return self.tris[e.tri_start:e.tri_end]

    def element_zrange(self, index: int) -> tuple[float, float] | None:
        e = self.elements[index]
        if e.tri_end <= e.tri_start:
            return None
        return (float(self.tri_zmin[e.tri_start:e.tri_end].min()),
                float(self.tri_zmax[e.tri_start:e.tri_end].max()))


def classify_elements(model, rules: ClassRules) -> list[tuple[object, Element]]:
    """Entities to triangulate with their roles (see the module docstring)."""
    candidates: list[tuple[object, Element]] = []
    index: dict[int, int] = {}
    skip = ("IfcSpatialStructureElement", "IfcOpeningElement", "IfcAnnotation", "IfcGrid",
            "IfcPort", "IfcVirtualElement")
    products = [p for p in model.by_type("IfcProduct")
                if not any(p.is_a(s) for s in skip) or p.is_a("IfcSpace")]
    filled_by: dict[int, str] = {}  # opening id -> "door" / "window"
    for rel in model.by_type("IfcRelFillsElement"):
        el = rel.RelatedBuildingElement
        kind = "door" if el.is_a("IfcDoor") else "window" if el.is_a("IfcWindow") else ""
        filled_by[rel.RelatingOpeningElement.id()] = kind
    for p in sorted(products, key=lambda e: e.id()):
        if getattr(p, "Representation", None) is None:
            continue
        chain = _aggregate_chain(p)
        el = Element(len(candidates), p.id(), p.GlobalId, p.is_a(), str(p.Name or ""),
                     _storey_of(chain))
        if p.is_a("IfcSpace"):
            el.space = not _is_external_space(p)
        else:
            el.obstacle = rules.is_obstacle(chain)
            el.floor = any(chain[0].is_a(c) for c in _FLOOR_CLASSES) or any(
                e.is_a("IfcRamp") for e in chain[1:])
            el.floor = el.floor and not _is_roof_slab(chain)
            el.door = any(e.is_a("IfcDoor") for e in chain)
            el.window = any(e.is_a("IfcWindow") for e in chain) and not el.door
        if el.obstacle or el.space or el.floor or el.door or el.window:
            index[p.id()] = len(candidates)
            candidates.append((p, el))
    # Openings of the hosts that are cut; doors and windows filling them need no geometry.
    represented: set[int] = set()
    openings: list[tuple[object, Element]] = []
    for rel in sorted(model.by_type("IfcRelVoidsElement"), key=lambda r: r.id()):
        host = rel.RelatingBuildingElement
        op = rel.RelatedOpeningElement
        hi = index.get(host.id())
        if hi is None or op.Representation is None:
            continue
        hel = candidates[hi][1]
        if not (hel.obstacle or hel.floor):
            continue
        el = Element(0, op.id(), op.GlobalId, op.is_a(), str(op.Name or ""), hel.storey,
                     opening=True, host=hi, fill=filled_by.get(op.id(), ""))
        openings.append((op, el))
        for frel in getattr(op, "HasFillings", None) or ():
            represented.add(frel.RelatedBuildingElement.id())
    out: list[tuple[object, Element]] = []
    for ent, el in candidates:
        if (el.door or el.window) and not el.obstacle:
            chain_ids = {e.id() for e in _aggregate_chain(ent)}
            if chain_ids & represented:
                continue  # its opening stands for it
        out.append((ent, el))
    out.extend(openings)
    # Re-index: hosts refer to their new positions.
    old_to_new = {id(el): i for i, (_, el) in enumerate(out)}
    host_new = {hi: old_to_new.get(id(candidates[hi][1]), -1) for hi in range(len(candidates))}
    for i, (_, el) in enumerate(out):
        el.index = i
        if el.opening:
            el.host = host_new[el.host]
    for _, el in out:
        if el.opening and el.host >= 0:
            out[el.host][1].openings.append(el.index)
    return out





def triangulate(model, entries: list[tuple[object, Element]], num_threads: int = 1,
                geometry_library: str = GEOMETRY_LIBRARY) -> ModelGeometry:
    """One geometry-iterator pass over the entities; elements without geometry are dropped."""
    import ifcopenshell.geom

    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    settings.set("disable-opening-subtractions", True)
    settings.set("weld-vertices", True)
    meshes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    ents = [e for e, _ in entries]
    if ents:
        it = ifcopenshell.geom.iterator(settings, model, max(int(num_threads), 1), include=ents,
                                        geometry_library=geometry_library)
        if it.initialize():
            while True:
                shape = it.get()
                geo = shape.geometry
                v = np.frombuffer(geo.verts_buffer, np.float64).reshape(-1, 3)
                f = np.frombuffer(geo.faces_buffer, np.int32).reshape(-1, 3)
                if len(f):
                    meshes[int(shape.id)] = (v.copy(), f.astype(np.int64))
                if not it.next():
                    break
    # Keep the elements that have triangles, in STEP-id order within each kind (iteration
    # order with threads is not deterministic).
    kept = [(ent, el) for ent, el in entries if ent.id() in meshes]
    new_index = {el.index: i for i, (_, el) in enumerate(kept)}
    verts, tris, owner = [], [], []
    nv = nt = 0
    elements = []
    for i, (ent, el) in enumerate(kept):
        v, f = meshes[ent.id()]
        el = dataclasses.replace(el, index=i, openings=[])
        el.host = new_index.get(el.host, -1) if el.opening else -1
        el.tri_start, el.tri_end = nt, nt + len(f)
        verts.append(v)
        tris.append(f + nv)
        owner.append(np.full(len(f), i, np.int32))
        nv += len(v)
        nt += len(f)
        elements.append(el)
    for el in elements:
        if el.opening and el.host >= 0:
            elements[el.host].openings.append(el.index)
    if elements:
        V = np.concatenate(verts)
        T = np.concatenate(tris)
        E = np.concatenate(owner)
    else:
        V, T, E = np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int32)
    z = V[:, 2][T] if len(T) else np.zeros((0, 3))
    return ModelGeometry(V, T, E, z.min(axis=1) if len(T) else np.zeros(0),
                         z.max(axis=1) if len(T) else np.zeros(0), elements)
