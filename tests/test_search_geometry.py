"""The distracted search's geometry against hand-computed cases (DESIGN.md §3): the fan
(apex, direction, half-angle and radius growth, whole-image fallback, full disc for a
still target), its raster mask against the point test, the greedy ball clustering, and
the LK-chain carry of a position through hand-made links."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hclt_cli.loop.search_geometry import (
    Fan,
    Link,
    carry,
    carry_along,
    cluster_points,
    fan_at,
    fan_mask,
    inside_fan,
)
from hclt_cli.params import RecoveryParams

P = RecoveryParams()
"""Table values: α₀ = π/6, r_α = π/30, ρ₀ = 2.0, r_ρ = 0.5, whole image above 30 %."""
IMAGE = (640, 480)
SMALL_AREA = 40.0 * 30.0  # 0.4 % of the image
DIAG = 50.0


def test_table_values_are_the_defaults():
    assert (P.alpha0, P.r_alpha, P.rho0, P.r_rho, P.whole_image_area) == pytest.approx(
        (math.pi / 6, math.pi / 30, 2.0, 0.5, 0.3))


# k   α_k = π/6 + (π/30)·k            R_k = 50·(2 + 0.5·k)
# 1   π/6 + π/30   = 6π/30  = 36°     50·2.5 = 125
# 4   π/6 + 4π/30  = 9π/30  = 54°     50·4   = 200
# 10  π/6 + 10π/30 = 15π/30 = 90°     50·7   = 350
# 20  π/6 + 20π/30 = 25π/30 = 150°    50·12  = 600
@pytest.mark.parametrize(("k", "degrees", "radius"),
                         [(1, 36.0, 125.0), (4, 54.0, 200.0), (10, 90.0, 350.0),
                          (20, 150.0, 600.0)])
def test_half_angle_and_radius_grow_linearly(k, degrees, radius):
    fan = fan_at(k, (100.0, 200.0), (3.0, 4.0), DIAG, SMALL_AREA, IMAGE, P)
    assert math.degrees(fan.half_angle) == pytest.approx(degrees)
    assert fan.radius == pytest.approx(radius)
    assert fan.apex_radius == pytest.approx(DIAG)  # the apex disc: one target diagonal
    assert not fan.whole_image


@pytest.mark.parametrize("k", [1, 7, 20])
def test_apex_follows_the_velocity_at_loss(k):
    fan = fan_at(k, (100.0, 200.0), (3.0, -4.0), DIAG, SMALL_AREA, IMAGE, P)
    assert fan.center == pytest.approx((100.0 + 3.0 * k, 200.0 - 4.0 * k))


@pytest.mark.parametrize(("v", "theta"), [
    ((3.0, 0.0), 0.0),                    # right
    ((0.0, 2.0), math.pi / 2),            # down (image y grows downwards)
    ((-2.0, 0.0), math.pi),               # left
    ((1.0, -1.0), -math.pi / 4),          # up-right
    ((-3.0, -3.0), -3 * math.pi / 4),     # up-left
])
def test_direction_is_atan2_of_the_velocity(v, theta):
    assert fan_at(3, (300.0, 200.0), v, DIAG, SMALL_AREA, IMAGE, P).theta == pytest.approx(theta)


def test_whole_image_when_the_target_covers_more_than_30_percent():
    w, h = IMAGE
    big = fan_at(1, (320.0, 240.0), (2.0, 0.0), 400.0, 0.31 * w * h, IMAGE, P)
    below = fan_at(1, (320.0, 240.0), (2.0, 0.0), 400.0, 0.29 * w * h, IMAGE, P)
    assert big.whole_image and not below.whole_image
    assert (fan_mask(big, (h, w)) == 255).all()
    corners = np.array([[0.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0]])
    assert inside_fan(big, corners).all()


def test_whole_image_once_the_half_angle_reaches_pi():
    # α_k ≥ π ⇔ π/6 + (π/30)·k ≥ π ⇔ k ≥ 25
    assert not fan_at(24, (320.0, 240.0), (2.0, 0.0), DIAG, SMALL_AREA, IMAGE, P).whole_image
    for k in (25, 26, 40):
        fan = fan_at(k, (320.0, 240.0), (2.0, 0.0), DIAG, SMALL_AREA, IMAGE, P)
        assert fan.whole_image, f"k = {k}: α_k = {fan.half_angle!r}, π = {math.pi!r}"


def test_a_nearly_still_target_searches_a_full_disc():
    # |v| = 0.22 < min_speed = 0.5
    fan = fan_at(2, (320.0, 240.0), (0.2, -0.1), DIAG, SMALL_AREA, IMAGE, P)
    assert fan.half_angle == pytest.approx(math.pi) and not fan.whole_image
    assert fan.radius == pytest.approx(DIAG * 3.0)
    # points behind, beside and ahead at 140 px (< R = 150) are all in; at 160 px none is
    for angle in np.linspace(-math.pi, math.pi, 12, endpoint=False):
        near = np.array([[320 + 140 * math.cos(angle), 240 + 140 * math.sin(angle)]])
        far = np.array([[320 + 160 * math.cos(angle), 240 + 160 * math.sin(angle)]])
        assert inside_fan(fan, near).all() and not inside_fan(fan, far).any()
    mask = fan_mask(fan, (480, 640))
    assert mask[240, 320 - 140] == mask[240 + 140, 320] == 255 and mask[240, 320 - 160] == 0


FAN_RIGHT = Fan(center=(200.0, 150.0), theta=0.0, half_angle=math.pi / 6, radius=120.0,
                apex_radius=20.0, whole_image=False)
FAN_UP_LEFT = Fan(center=(300.0, 250.0), theta=-3 * math.pi / 4, half_angle=math.radians(70),
                  radius=150.0, apex_radius=25.0, whole_image=False)
FAN_LEFT_WIDE = Fan(center=(260.0, 160.0), theta=math.pi, half_angle=math.radians(130),
                    radius=140.0, apex_radius=15.0, whole_image=False)


def test_inside_fan_hand_points():
    pts = np.array([
        [300.0, 150.0],   # straight ahead, 100 px < R
        [300.0, 200.0],   # 26.6° off axis (< 30°), 112 px: in the sector
        [250.0, 150.0 - 40.0],  # 38.7° off axis, 64 px: outside the angle
        [330.0, 150.0],   # ahead but 130 px > R: beyond the radius
        [190.0, 160.0],   # behind the apex, 14 px: inside the apex disc
        [170.0, 150.0],   # behind the apex, 30 px: outside everything
    ])
    assert inside_fan(FAN_RIGHT, pts).tolist() == [True, True, False, False, True, False]


def _margin(fan: Fan, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Distance of each pixel to the nearest boundary of the sector or of the apex disc:
    near a boundary the raster and the point test may round differently."""
    dx, dy = x - fan.center[0], y - fan.center[1]
    dist = np.hypot(dx, dy)
    off = np.abs((np.arctan2(dy, dx) - fan.theta + math.pi) % (2 * math.pi) - math.pi)
    to_edge_line = dist * np.abs(np.sin(np.clip(off - fan.half_angle, -math.pi / 2, math.pi / 2)))
    return np.minimum.reduce([np.abs(dist - fan.radius), np.abs(dist - fan.apex_radius),
                              to_edge_line])


@pytest.mark.parametrize("fan", [FAN_RIGHT, FAN_UP_LEFT, FAN_LEFT_WIDE],
                         ids=["right", "up-left", "left-wide"])
def test_mask_agrees_with_the_point_test_on_a_grid(fan):
    rows, cols = 400, 480
    y, x = np.mgrid[0:rows:3, 0:cols:3]
    x, y = x.ravel().astype(float), y.ravel().astype(float)
    mask = fan_mask(fan, (rows, cols))
    raster = mask[y.astype(int), x.astype(int)] == 255
    test = inside_fan(fan, np.stack([x, y], axis=1))
    clear = _margin(fan, x, y) > 2.0
    assert clear.sum() > 0.9 * len(x)
    assert test[clear].sum() > 200 and (~test[clear]).sum() > 200  # both sides are exercised
    assert (raster[clear] == test[clear]).all()


def test_mask_at_a_working_scale():
    """The mask of a half-size working image marks the same points as the frame's."""
    frame_pts = np.array([[300.0, 150.0], [330.0, 150.0], [190.0, 160.0], [250.0, 110.0]])
    mask = fan_mask(FAN_RIGHT, (200, 240), scale=0.5)
    half = (frame_pts * 0.5).round().astype(int)
    raster = mask[half[:, 1], half[:, 0]] == 255
    expected = [True, False, True, False]
    assert raster.tolist() == inside_fan(FAN_RIGHT, frame_pts).tolist() == expected


def _blob(center, n, spread, seed):
    rng = np.random.default_rng(seed)
    return np.asarray(center) + rng.uniform(-spread, spread, (n, 2))


def test_two_blobs_farther_than_eps_are_two_clusters_largest_first():
    small = _blob((50, 50), 4, 5, 1)      # 4 points within a 10 px square
    large = _blob((200, 60), 9, 5, 2)     # 9 points, 150 px away
    points = np.vstack([small, large])
    groups = cluster_points(points, eps=20.0)
    assert [len(g) for g in groups] == [9, 4]
    assert sorted(groups[0].tolist()) == list(range(4, 13))
    assert sorted(groups[1].tolist()) == list(range(4))


def test_a_chain_is_cut_into_balls_of_radius_eps():
    """Greedy ball clustering, not single linkage: a chain of points 9 px apart (ε = 10)
    is not one image-wide group but groups of at most a seed and its ε-neighbours.
    Neighbour counts (self included): the ends 2, the rest 3; the first densest seed is
    point 1 → {0, 1, 2}; then point 4 → {3, 4, 5}; point 7 → {6, 7, 8}; last {9, 10}."""
    chain = np.array([[10.0 + 9.0 * i, 40.0] for i in range(11)])
    groups = cluster_points(chain, eps=10.0)
    assert [sorted(g.tolist()) for g in groups] == [[0, 1, 2], [3, 4, 5], [6, 7, 8], [9, 10]]


def test_clusters_partition_the_points_and_stay_within_two_eps():
    rng = np.random.default_rng(7)
    centres = [(60, 60), (90, 80), (300, 200)]
    points = np.vstack([_blob(c, 15, 25, s) for s, c in enumerate(centres)])
    points = np.vstack([points, rng.uniform(0, 400, (30, 2))])
    eps = 20.0
    groups = cluster_points(points, eps)
    assert sorted(np.concatenate(groups).tolist()) == list(range(len(points)))
    for g in groups:
        d = np.linalg.norm(points[g][:, None] - points[g][None], axis=2)
        assert d.max() <= 2 * eps + 1e-9
    sizes = [len(g) for g in groups]
    assert sizes == sorted(sizes, reverse=True)  # the densest seed first, so largest first


def _greedy_by_definition(points: np.ndarray, eps: float) -> list[list[int]]:
    """The rule as stated, every count made afresh: the free point with the most free
    points within ``eps`` (itself included; the first such on a tie) takes them."""
    def near(i: int, free: list[int]) -> list[int]:
        return [j for j in free if math.dist(points[i], points[j]) <= eps]

    free = list(range(len(points)))
    groups = []
    while free:
        seed = max(free, key=lambda i: (len(near(i, free)), -i))
        groups.append(near(seed, free))
        free = [j for j in free if j not in groups[-1]]
    return groups


def test_clusters_follow_the_greedy_rule_as_stated():
    """The counts are kept up to date as groups are taken, and the isolated points left at
    the end are taken in one go: the groups must be those of the rule made afresh, in the
    same order, on clouds with dense blobs, chains and isolated points."""
    rng = np.random.default_rng(11)
    for trial in range(40):
        blobs = [_blob(tuple(rng.uniform(0, 300, 2)), int(rng.integers(1, 12)), 15, trial + k) for k in range(3)]
        points = np.vstack([*blobs, rng.uniform(0, 300, (int(rng.integers(0, 40)), 2))]).astype(np.float32)
        eps = float(rng.uniform(5, 40))
        assert [g.tolist() for g in cluster_points(points, eps)] == _greedy_by_definition(points, eps), trial


def test_isolated_points_are_their_own_clusters_and_empty_input_none():
    points = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]])
    assert sorted(len(g) for g in cluster_points(points, eps=50.0)) == [1, 1, 1]
    assert cluster_points(np.empty((0, 2)), eps=10.0) == []


def _link(src, shift):
    src = np.asarray(src, float)
    return Link(src, src + np.asarray(shift, float))


GRID = np.array([[x, y] for x in range(0, 200, 20) for y in range(0, 200, 20)], float)


def test_carry_by_a_pure_translation_is_exact():
    moved = carry((57.3, 81.9), _link(GRID, (3.5, -2.25)), radius=30.0)
    assert moved == pytest.approx((60.8, 79.65))


def test_carry_follows_the_region_near_the_position():
    left = GRID[GRID[:, 0] < 100]
    right = GRID[GRID[:, 0] >= 100]
    link = Link(np.vstack([left, right]), np.vstack([left + (5.0, 0.0), right + (0.0, 4.0)]))
    assert carry((30.0, 100.0), link, radius=25.0) == pytest.approx((35.0, 100.0))
    assert carry((170.0, 100.0), link, radius=25.0) == pytest.approx((170.0, 104.0))


def test_carry_uses_the_median_so_an_outlier_does_not_pull():
    src = np.array([[50.0, 50.0], [52.0, 50.0], [50.0, 52.0], [48.0, 50.0], [50.0, 48.0]])
    dst = src + np.array([[2.0, 1.0], [2.0, 1.0], [2.0, 1.0], [40.0, -30.0], [2.0, 1.0]])
    assert carry((50.0, 50.0), Link(src, dst), radius=10.0) == pytest.approx((52.0, 51.0))


def test_carry_without_nearby_points_uses_the_nearest_five():
    near5 = np.array([[100.0, 100.0], [104.0, 100.0], [100.0, 104.0], [96.0, 100.0], [100.0, 96.0]])
    far = np.array([[300.0, 300.0], [310.0, 300.0], [300.0, 310.0], [290.0, 300.0], [300.0, 290.0],
                    [320.0, 320.0]])
    link = Link(np.vstack([near5, far]), np.vstack([near5 + (1.0, -1.0), far + (20.0, 20.0)]))
    # the closest point is 60 px away, beyond the 10 px radius: the nearest 5 decide
    assert carry((160.0, 100.0), link, radius=10.0) == pytest.approx((161.0, 99.0))


def test_carry_along_an_empty_link_does_not_move():
    empty = Link(np.empty((0, 2), np.float32), np.empty((0, 2), np.float32))
    assert carry((12.0, 34.0), empty, radius=10.0) == (12.0, 34.0)
    chain = [empty, _link(GRID, (1.0, 1.0)), empty]
    assert carry_along((12.0, 34.0), chain, radius=30.0) == pytest.approx((13.0, 35.0))
    assert carry_along((12.0, 34.0), [], radius=10.0) == (12.0, 34.0)


def test_carry_along_composes_three_links_each_at_the_carried_position():
    """Link 1 moves everything right by 50, so the position (40, 100) lands at (90, 100);
    link 2 moves the left half (x < 70) down by 10 but the right half up by 7: the carried
    position is in the right half, so it goes up (the starting one would have gone down);
    link 3 is a translation by (-3, 2)."""
    l1 = _link(GRID, (50.0, 0.0))
    left, right = GRID[GRID[:, 0] < 70], GRID[GRID[:, 0] >= 70]
    l2 = Link(np.vstack([left, right]), np.vstack([left + (0.0, 10.0), right + (0.0, -7.0)]))
    l3 = _link(GRID, (-3.0, 2.0))
    assert carry_along((40.0, 100.0), [l1, l2, l3], radius=15.0) == pytest.approx((87.0, 95.0))
