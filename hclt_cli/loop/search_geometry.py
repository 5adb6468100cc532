"""The geometry of the distracted search (paper §3.4.2): the expanding fan, the clustering
of its corners into candidates, and the Lucas–Kanade chain that carries a position from
a buffered frame to a later one. Pure functions on numbers and arrays, so each can be
pinned by a hand-made case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from hclt_cli.params import RecoveryParams


@dataclass(frozen=True, slots=True)
class Fan:
    """The search region ``k`` frames after the loss.

    A circular sector with its apex at the predicted position
    ``p_pred = p_loss + v_loss·k``, opening along the velocity direction ``θ_vel`` with
    half-angle ``α_k = α₀ + r_α·k`` and radius ``R_k = d·(ρ₀ + r_ρ·k)``; plus a disc of
    one target diagonal around the apex, so the predicted position itself is searched.
    ``whole_image`` replaces all of it by the full frame: when the target covers more
    than ``whole_image_area`` of the image or once ``α_k ≥ π``. A target that was nearly
    still at loss has no direction: its fan is a full disc of radius ``R_k``.
    """

    center: tuple[float, float]
    theta: float
    half_angle: float
    radius: float
    apex_radius: float
    whole_image: bool


def fan_at(k: int, p_loss: tuple[float, float], v_loss: tuple[float, float], diag: float,
           target_area: float, image_size: tuple[int, int], params: RecoveryParams) -> Fan:
    """The fan of frame ``k`` (1 = the first frame after the loss)."""
    w, h = image_size
    # A prediction that runs off the image is held at the border where the target left:
    # it can only come back from there.
    center = (min(max(p_loss[0] + v_loss[0] * k, 0.0), float(w)), min(max(p_loss[1] + v_loss[1] * k, 0.0), float(h)))
    alpha = params.alpha0 + params.r_alpha * k
    whole = target_area > params.whole_image_area * w * h or alpha >= math.pi - 1e-9
    half = math.pi if math.hypot(*v_loss) < params.min_speed else min(alpha, math.pi)
    radius = diag * (params.rho0 + params.r_rho * k)
    theta = math.atan2(v_loss[1], v_loss[0])
    return Fan(center, theta, half, radius, diag, whole)


def fan_mask(fan: Fan, shape: tuple[int, int], scale: float = 1.0) -> np.ndarray:
    """uint8 mask (255 inside) of ``fan`` on an image of ``shape`` = (rows, cols) whose
    coordinates are the frame's times ``scale``."""
    rows, cols = shape
    if fan.whole_image:
        return np.full((rows, cols), 255, np.uint8)
    mask = np.zeros((rows, cols), np.uint8)
    cx, cy = fan.center[0] * scale, fan.center[1] * scale
    center = (int(round(cx)), int(round(cy)))
    radius = max(1, int(round(fan.radius * scale)))
    if fan.half_angle >= math.pi:
        cv2.circle(mask, center, radius, 255, -1)
    else:
        theta = math.degrees(fan.theta)
        half = math.degrees(fan.half_angle)
        cv2.ellipse(mask, center, (radius, radius), 0.0, theta - half, theta + half, 255, -1)
    cv2.circle(mask, center, max(1, int(round(fan.apex_radius * scale))), 255, -1)
    return mask


def inside_fan(fan: Fan, points: np.ndarray) -> np.ndarray:
    """Boolean per point (n, 2): inside the sector or the apex disc (or whole image)."""
    if fan.whole_image:
        return np.ones(len(points), bool)
    d = points - np.array(fan.center)
    dist = np.hypot(d[:, 0], d[:, 1])
    angle = np.abs((np.arctan2(d[:, 1], d[:, 0]) - fan.theta + math.pi) % (2 * math.pi) - math.pi)
    in_sector = (dist <= fan.radius) & (angle <= fan.half_angle + 1e-9)
    return in_sector | (dist <= fan.apex_radius)


def cluster_points(points: np.ndarray, eps: float) -> list[np.ndarray]:
    """Groups of points within ``eps`` of a seed point, densest seed first; each group is
    an array of indices.

    Greedy ball clustering: the point with the most unassigned neighbours within ``eps``
    seeds a group of those neighbours, and so on until every point is assigned. With
    ``eps = sqrt(w·h)`` of the target at loss, a group is at most about one target in
    size — single-linkage clustering would instead chain a textured background into one
    image-wide group whose centroid means nothing.
    """
    n = len(points)
    if n == 0:
        return []
    # The pairwise distances axis by axis: the same numbers as ``np.linalg.norm`` over the
    # broadcast (n, n, 2) differences, at a fraction of its cost.
    dx = points[:, 0, None] - points[None, :, 0]
    dy = points[:, 1, None] - points[None, :, 1]
    near = np.sqrt(dx * dx + dy * dy) <= eps
    free = np.ones(n, bool)
    # Each free point's free neighbours (itself included), kept up to date as groups are
    # taken, instead of counted afresh for every group; assigned points count 0.
    counts = near.sum(axis=1)
    groups: list[np.ndarray] = []
    while free.any():
        seed = int(np.argmax(counts))
        if counts[seed] == 1:  # only isolated points are left: one group each, in index order
            groups.extend(np.nonzero(free)[0][:, None])
            break
        members = np.nonzero(near[seed] & free)[0]
        free[members] = False
        counts -= near[:, members].sum(axis=1)
        counts[members] = 0
        groups.append(members)
    return groups


@dataclass(frozen=True, slots=True)
class Link:
    """LK correspondences from one buffered frame to the next: ``src[i]`` in the earlier
    frame is ``dst[i]`` in the later one (frame coordinates)."""

    src: np.ndarray
    dst: np.ndarray


def carry(position: tuple[float, float], link: Link, radius: float) -> tuple[float, float]:
    """Move ``position`` one frame along ``link``: by the median displacement of the
    linked points within ``radius`` of it (the nearest 5 when none is that close; no
    motion when the link has no points)."""
    if len(link.src) == 0:
        return position
    p = np.array(position)
    dist = np.linalg.norm(link.src - p, axis=1)
    near = dist <= radius
    if not near.any():
        near = np.argsort(dist)[: min(5, len(dist))]
    shift = np.median(link.dst[near] - link.src[near], axis=0)
    return float(p[0] + shift[0]), float(p[1] + shift[1])


def carry_along(position: tuple[float, float], links: list[Link], radius: float) -> tuple[float, float]:
    """Carry a position through consecutive links (frame i → i+1 → … → last)."""
    for link in links:
        position = carry(position, link, radius)
    return position
