"""Furniture and posters for the procedural apartments: what stands in a room.

Used by :mod:`anyimagenav.sim.procedural`; rooms are CCW convex polygons (2-D,
metres), doors are door-centre points, and ``placed`` collects the (centre,
radius) footprints already taken so that nothing overlaps.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from anyimagenav.sim.mesh_builder import MeshBuilder
from anyimagenav.sim.scene import SceneObject

__all__ = ["furnish_room", "inside_convex", "place_poster"]


def inside_convex(poly: NDArray[np.float64], pts: NDArray[np.float64], margin: float) -> bool:
    """Whether all ``pts`` lie inside the CCW convex polygon by at least ``margin``."""
    n = len(poly)
    for k in range(n):
        a, b = poly[k], poly[(k + 1) % n]
        e = b - a
        ln = float(np.linalg.norm(e))
        if ln < 1e-9:
            continue
        inward = np.array([-e[1], e[0]]) / ln
        if np.any((pts - a) @ inward < margin):
            return False
    return True


def _edge_frames(
    room: NDArray[np.float64],
) -> list[tuple[NDArray[np.float64], NDArray[np.float64], float]]:
    """(start, unit direction, length) of each CCW room edge; inward normal is left of it."""
    out = []
    for k in range(len(room)):
        a, b = room[k], room[(k + 1) % len(room)]
        ln = float(np.linalg.norm(b - a))
        if ln > 1e-6:
            out.append((a, (b - a) / ln, ln))
    return out


def _far_from_doors(
    pts: NDArray[np.float64], doors: list[NDArray[np.float64]], dist: float
) -> bool:
    return all(float(np.min(np.linalg.norm(pts - d, axis=1))) >= dist for d in doors)


def _free(
    centre: NDArray[np.float64], radius: float, placed: list[tuple[NDArray[np.float64], float]]
) -> bool:
    return all(float(np.linalg.norm(centre - c)) >= radius + r for c, r in placed)


_FURNITURE = (
    # category, length range, depth range, height range
    ("table", (0.9, 1.6), (0.6, 0.9), (0.7, 0.78)),
    ("cabinet", (0.6, 1.4), (0.4, 0.6), (0.6, 1.9)),
    ("sofa", (1.4, 2.0), (0.8, 0.95), (0.75, 0.9)),
    ("bed", (1.9, 2.1), (1.0, 1.6), (0.45, 0.6)),
    ("shelf", (0.8, 1.2), (0.3, 0.4), (1.6, 2.0)),
    ("wall_shelf", (0.8, 1.4), (0.25, 0.35), (1.35, 1.45)),
)


def furnish_room(
    mb: MeshBuilder,
    rng: np.random.Generator,
    room: NDArray[np.float64],
    doors: list[NDArray[np.float64]],
    placed: list[tuple[NDArray[np.float64], float]],
    furn_tex: list[int],
    wood_tex: int,
    *,
    furniture_per_room: tuple[int, int],
    wall_thickness_m: float,
    door_width_m: float,
) -> None:
    """Place ``furniture_per_room`` pieces (a random count in the range) in ``room``."""
    n = int(rng.integers(furniture_per_room[0], furniture_per_room[1] + 1))
    edges = _edge_frames(room)
    t = wall_thickness_m
    for _ in range(n):
        for _try in range(30):
            cat, lr, dr, hr = _FURNITURE[int(rng.integers(len(_FURNITURE)))]
            length, dep, hgt = rng.uniform(*lr), rng.uniform(*dr), rng.uniform(*hr)
            a, e, ln = edges[int(rng.integers(len(edges)))]
            inward = np.array([-e[1], e[0]])
            free_table = cat == "table" and rng.random() < 0.6
            if free_table:
                # A table in the open: anywhere inside the room, any heading.
                lo, hi = room.min(axis=0), room.max(axis=0)
                centre = rng.uniform(lo, hi)
                yaw = float(rng.uniform(0, math.pi))
            else:
                if ln < length + 0.4:
                    continue
                s = rng.uniform(length / 2 + 0.2, ln - length / 2 - 0.2)
                centre = a + e * s + inward * (t / 2 + dep / 2 + 0.03)
                yaw = math.atan2(e[1], e[0])
            ax = np.array([math.cos(yaw), math.sin(yaw)])
            ay = np.array([-ax[1], ax[0]])
            corners = np.array(
                [
                    centre + sx * ax * length / 2 + sy * ay * dep / 2
                    for sx in (-1, 1)
                    for sy in (-1, 1)
                ]
            )
            if not inside_convex(room, corners, t / 2 + 0.01):
                continue
            radius = 0.5 * math.hypot(length, dep)
            if not _far_from_doors(corners, doors, door_width_m + 0.3):
                continue
            if not _far_from_doors(centre[None, :], doors, radius + door_width_m):
                continue
            if cat != "wall_shelf" and not _free(centre, radius, placed):
                continue
            obj_id = f"{cat}_{len(mb.objects)}"
            z0 = 0.0 if cat != "wall_shelf" else hgt - 0.05
            z1 = hgt
            obj = mb.add_object(
                SceneObject(
                    object_id=obj_id,
                    category=cat,
                    center_xyz=(float(centre[0]), float(centre[1]), (z0 + z1) / 2),
                    size_xyz=(float(length), float(dep), float(z1 - z0)),
                    yaw_rad=float(yaw),
                    front_xy=None if free_table else (float(inward[0]), float(inward[1])),
                )
            )
            tex = furn_tex[int(rng.integers(len(furn_tex)))]
            if cat == "table":
                # Top and four legs: blocks the body band, the floor stays visible under it.
                mb.add_box(centre, (length, dep), yaw, hgt - 0.05, hgt, wood_tex, 0.8, obj=obj)
                for sx in (-1, 1):
                    for sy in (-1, 1):
                        leg = centre + sx * ax * (length / 2 - 0.06) + sy * ay * (dep / 2 - 0.06)
                        mb.add_box(leg, (0.05, 0.05), yaw, 0.0, hgt - 0.05, wood_tex, 0.8, obj=obj)
            elif cat == "sofa":
                mb.add_box(centre, (length, dep), yaw, 0.0, 0.45, tex, 0.5, obj=obj)
                back = centre - ay * (dep / 2 - 0.1)
                mb.add_box(back, (length, 0.2), yaw, 0.45, hgt, tex, 0.5, obj=obj)
            elif cat == "shelf":
                mb.add_box(centre, (length, dep), yaw, 0.0, hgt, wood_tex, 0.8, obj=obj)
                # Books: coloured blocks on the front face make it distinctive.
                for _ in range(int(rng.integers(6, 14))):
                    bx = rng.uniform(-length / 2 + 0.05, length / 2 - 0.05)
                    bz = rng.uniform(0.2, hgt - 0.3)
                    col = tuple(int(c) for c in rng.integers(30, 255, 3))
                    p = centre + ax * bx + ay * (dep / 2 + 0.01)
                    mb.add_box(
                        p, (0.04 + 0.04 * rng.random(), 0.02), yaw, bz, bz + 0.25, -1, 1.0, col, obj
                    )
            else:
                mb.add_box(centre, (length, dep), yaw, z0, z1, tex, 0.6, obj=obj)
            if cat != "wall_shelf":
                placed.append((centre, radius))
            break


def place_poster(
    mb: MeshBuilder,
    rng: np.random.Generator,
    room: NDArray[np.float64],
    doors: list[NDArray[np.float64]],
    placed: list[tuple[NDArray[np.float64], float]],
    image: NDArray[np.uint8],
    label: str,
    *,
    wall_thickness_m: float,
    door_width_m: float,
) -> bool:
    """Hang ``image`` on one of ``room``'s walls; False when no free spot was found."""
    edges = _edge_frames(room)
    t = wall_thickness_m
    for _try in range(30):
        a, e, ln = edges[int(rng.integers(len(edges)))]
        w = rng.uniform(0.6, 1.2)
        hgt = w * rng.uniform(0.6, 1.2)
        if ln < w + 0.6:
            continue
        s = rng.uniform(w / 2 + 0.3, ln - w / 2 - 0.3)
        inward = np.array([-e[1], e[0]])
        centre = a + e * s + inward * (t / 2 + 0.012)
        ends = np.array([centre - e * w / 2, centre + e * w / 2])
        if not _far_from_doors(ends, doors, door_width_m / 2 + 0.2) or not _far_from_doors(
            centre[None, :], doors, w / 2 + door_width_m / 2 + 0.2
        ):
            continue
        # Keep posters clear of tall furniture standing in front of them.
        if not _free(centre, w / 2, [(c, r) for c, r in placed]):
            continue
        zc = rng.uniform(1.25, 1.6)
        tex = mb.add_texture(image)
        obj = mb.add_object(
            SceneObject(
                object_id=f"poster_{len(mb.objects)}",
                category="poster",
                center_xyz=(float(centre[0]), float(centre[1]), float(zc)),
                size_xyz=(float(w), 0.01, float(hgt)),
                yaw_rad=float(math.atan2(e[1], e[0])),
                front_xy=(float(inward[0]), float(inward[1])),
                source=label,
            )
        )
        # Seen from inside the room the wall runs right-to-left along e, so the
        # poster's left edge is at +e.
        left, right = centre + e * w / 2, centre - e * w / 2
        corners = [
            [left[0], left[1], zc + hgt / 2],
            [right[0], right[1], zc + hgt / 2],
            [right[0], right[1], zc - hgt / 2],
            [left[0], left[1], zc - hgt / 2],
        ]
        mb.add_quad(corners, tex, (1.0, 1.0), obj=obj)
        return True
    return False
