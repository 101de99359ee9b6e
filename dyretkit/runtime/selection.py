"""Command -> primitive: nearest neighbour in the library's normalised descriptor space.

Each descriptor axis is scaled by the archive's box so that one grid cell is as far in turn rate as in
speed. Among the primitives within `tie_tolerance` of the nearest, the fittest wins (the paper's fitness
is stability: prefer the steadier of two gaits that do the same). Hysteresis keeps the current primitive
until another is nearer by a margin, so a noisy command does not chatter between neighbours. A command
the library cannot reach (nearest primitive beyond `reach_radius`, or outside the box) saturates to the
nearest reachable behaviour; that is reported once per episode, not every tick.

A library that stores its gaits' spread across scenarios (schema 1.1, `Primitive.spread`) is searched by
cost instead of distance: among the neighbours at most `reliability_margin` farther than the nearest,

    cost = sqrt(d^2 + (spread_weight * s)^2) + fall_weight * fall_rate

where d is the normalised distance to the gait's label and s the normalised spread (std of turn rate and
speed over the box widths, combined like d). sqrt(d^2 + s^2) is the root-mean-square distance between
the command and what the gait delivers across scenarios, so a reliable gait slightly farther beats an
unreliable one nearer. Ties (within `tie_tolerance` of the lowest cost) still go to the fittest, and
hysteresis compares costs. Without spread data the selection is the distance rule above, unchanged.
docs/runtime.md gives the numbers and why.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dyretkit.errors import UserError
from dyretkit.library.primitive import Primitive, PrimitiveLibrary


@dataclass
class Selection:
    """The selector's answer for one tick. `saturated`: the target lay outside the library's descriptor ranges
    or farther than the reach radius from every primitive: the library has no gait for what was asked."""

    index: int
    primitive: Primitive
    distance: float  # normalised distance from the (clipped) target to the chosen primitive
    saturated: bool
    newly_saturated: bool  # True on the first tick of a saturation episode (say so once)


class Selector:
    """Picks the primitive for a command: nearest in the library's normalised descriptor space, ties broken by
    fitness, with hysteresis so the gait does not flicker between neighbours."""

    def __init__(self, library: PrimitiveLibrary, tie_tolerance: float = 0.01, hysteresis: float = 0.025,
                 reach_radius: float = 0.1, neighbours: int = 8, reliability_margin: float = 0.05,
                 spread_weight: float = 1.0, fall_weight: float = 1.0):
        if not library.primitives:
            raise UserError(f"library '{library.name}' has no primitives")
        self.library = library
        try:
            lo_t, hi_t = (float(v) for v in library.descriptor_ranges["turn_rate"])
            lo_s, hi_s = (float(v) for v in library.descriptor_ranges["speed"])
        except (KeyError, TypeError, ValueError):
            raise UserError(f"library '{library.name}': descriptor_ranges needs turn_rate and speed "
                            "as (low, high)") from None
        if not (hi_t > lo_t and hi_s > lo_s):
            raise UserError(f"library '{library.name}': descriptor ranges must have low < high")
        self.lo = np.array([lo_t, lo_s])
        self.width = np.array([hi_t - lo_t, hi_s - lo_s])
        self._box = (tuple(self.lo.tolist()), tuple(self.width.tolist()))  # the tick's normalise, as floats
        d = library.descriptors()
        if not np.all(np.isfinite(d)):
            raise UserError(f"library '{library.name}': a primitive has a non-finite descriptor")
        self.points = (d - self.lo) / self.width
        self.fitness = np.array([p.fitness for p in library.primitives], dtype=np.float64)
        self.k = min(int(neighbours), len(self.points))
        self.tie_tolerance = tie_tolerance
        self.hysteresis = hysteresis
        self.reach_radius = reach_radius
        self.reliability_margin = reliability_margin
        # normalised spread s and fall rate per primitive; None: unknown, select by distance alone
        self.spread: np.ndarray | None = None
        self.fall_rate: np.ndarray | None = None
        if library.has_spread:
            sp = [p.spread for p in library.primitives if p.spread is not None]
            std = np.array([[x.turn_rate_std, x.speed_std] for x in sp], dtype=np.float64) / self.width
            self.spread = spread_weight * np.hypot(std[:, 0], std[:, 1])
            self.fall_rate = fall_weight * np.array([x.fall_rate for x in sp], dtype=np.float64)
        # (N,) bool, gaits selection must not pick unless every gait is (tip_guard.TipGuard's mask, shared
        # with it: the memo below keys on its contents); None: none
        self.avoid: np.ndarray | None = None
        self.current: int | None = None
        self._saturated = False
        self._memo: tuple[tuple, tuple[int, float, float]] | None = None  # the last pick, by its inputs
        self._allowed_memo: tuple[bytes | None, np.ndarray | None, np.ndarray, np.ndarray] | None = None

    def normalise(self, turn_rate: float, speed: float) -> np.ndarray:
        """(turn rate rad/s, speed m/s) -> the unit square of the library's descriptor ranges, where distances
        are measured. Note the order: turn rate first, as the archive's axes are; `select` takes speed
        first."""
        t, s = float(turn_rate), float(speed)  # what an array of them holds
        (lo_t, lo_s), (w_t, w_s) = self._box
        return np.array([(t - lo_t) / w_t, (s - lo_s) / w_s])  # numpy's (z - lo) / width, in floats

    def denormalise(self, z: np.ndarray) -> tuple[float, float]:
        """A point of the unit square back to (turn rate rad/s, speed m/s): the inverse of `normalise`."""
        d = self.lo + np.asarray(z) * self.width
        return float(d[0]), float(d[1])

    def reset(self) -> None:
        """Forget the current primitive and the saturation episode: after a re-arm the first pick has no
        hysteresis to honour and a saturated target is reported again."""
        self.current = None
        self._saturated = False

    def select_normalised(self, z: np.ndarray) -> Selection:
        """Pick for a target `z` (normalised turn rate, speed); finite input required."""
        t, s = z.tolist() if type(z) is np.ndarray and z.dtype == np.float64 and z.ndim == 1 else (float(v) for v in z)
        outside = t < 0.0 or s < 0.0 or t > 1.0 or s > 1.0
        # the pick is a function of the clipped target and the current primitive: a target held from one
        # tick to the next (a command stands for seconds at 100 Hz) is the last pick again, not re-searched
        key = (min(max(t, 0.0), 1.0), min(max(s, 0.0), 1.0), self.current,
               None if self.avoid is None else self.avoid.tobytes())
        memo = self._memo
        if memo is not None and memo[0] == key:
            best, best_d, nearest = memo[1]
        else:
            best, best_d, nearest = self._search(np.array(key[:2]))  # np.clip(z, 0, 1)'s values
            self._memo = (key, (best, best_d, nearest))
        self.current = best
        saturated = outside or nearest > self.reach_radius
        newly = saturated and not self._saturated
        self._saturated = saturated
        return Selection(best, self.library.primitives[best], best_d, saturated, newly)

    def would_pick(self, z: np.ndarray) -> int:
        """The primitive `select_normalised(z)` would pick now, without picking it: the current primitive
        (which its hysteresis honours) and the saturation episode stay as they were."""
        current, saturated = self.current, self._saturated
        try:
            return self.select_normalised(z).index
        finally:
            self.current, self._saturated = current, saturated

    def _search(self, zc: np.ndarray) -> tuple[int, float, float]:
        """The pick for the clipped target `zc`: its index and distance, and the nearest primitive's distance."""
        dist, idx = self.nearest(zc)
        if self.spread is None:
            near = dist <= dist[0] + self.tie_tolerance
            cand = idx[near]
            best = int(cand[np.argmax(self.fitness[cand])])
            best_d = float(np.hypot(*(self.points[best] - zc)))
            if self.current is not None and self.current != best and self._allowed(self.current):
                cur_d = float(np.hypot(*(self.points[self.current] - zc)))
                if cur_d <= best_d + self.hysteresis:
                    best, best_d = self.current, cur_d
        else:
            best, best_d = self._by_cost(zc, dist, idx)
        return best, best_d, float(dist[0])

    def _allowed(self, index: int) -> bool:
        return self.avoid is None or not bool(self.avoid[index]) or bool(self.avoid.all())

    def nearest(self, zc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The `k` primitives nearest to `zc` that selection may pick (the tip guard's `avoid` mask left out,
        unless it leaves none): their distances, ascending, and indices (equal distances in index order).
        What `tree.query(zc, k)` answers on the allowed points, the same distances bit for bit (sqrt(dx^2 +
        dy^2)), by a search of every point: on a library's few hundred points four numpy calls cost a third
        of the tree's query (tests/test_library_spread.py compares the two)."""
        allowed, px, py = self._allowed_points()
        t, s = np.asarray(zc, dtype=np.float64).tolist()
        dx, dy = px - t, py - s
        d2 = dx * dx + dy * dy  # ((points - zc) ** 2).sum(axis=1): a sum of two is one add
        k = min(self.k, len(d2))
        near = np.argpartition(d2, k - 1)[:k] if k < len(d2) else np.arange(len(d2))
        pairs = sorted(zip(d2[near].tolist(), near.tolist(), strict=True))
        idx = np.array([p[1] for p in pairs], dtype=np.intp)
        return np.sqrt([p[0] for p in pairs]), idx if allowed is None else allowed[idx]

    def _allowed_points(self) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """The indices selection may pick (None: every one) and their points' two coordinates, kept by the
        avoid mask's contents (the tip guard changes it in place: a new mask is a new key, read that very
        search)."""
        key = None if self.avoid is None else self.avoid.tobytes()
        memo = self._allowed_memo
        if memo is not None and memo[0] == key:
            return memo[1], memo[2], memo[3]
        allowed = None
        if self.avoid is not None and self.avoid.any() and not self.avoid.all():
            allowed = np.flatnonzero(~self.avoid)
        points = self.points if allowed is None else self.points[allowed]
        px, py = points[:, 0].copy(), points[:, 1].copy()
        self._allowed_memo = (key, allowed, px, py)
        return allowed, px, py

    def cost(self, index: int | np.ndarray, zc: np.ndarray) -> np.ndarray:
        """Expected normalised miss of primitive(s) `index` at target `zc` (spread libraries only)."""
        return self._costs(index, zc)[1]

    def _costs(self, index: int | np.ndarray, zc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance, cost) of primitive(s) `index` at `zc`: `cost`, with the distance it starts from."""
        if self.spread is None or self.fall_rate is None:
            raise ValueError("cost() needs a library with spread statistics")
        d = np.hypot(*(self.points[index] - zc).T)
        return d, np.hypot(d, self.spread[index]) + self.fall_rate[index]

    def _by_cost(self, zc: np.ndarray, dist: np.ndarray, idx: np.ndarray) -> tuple[int, float]:
        cand = idx[dist <= dist[0] + self.reliability_margin]
        d, cost = self._costs(cand, zc)
        tied = cand[cost <= cost.min() + self.tie_tolerance]
        best = int(tied[np.argmax(self.fitness[tied])])
        # a candidate's cost and distance as the vector gave them: a ufunc's value of one element is the
        # same alone or in an array (tests/test_library_spread.py checks it on the shipped libraries)
        where = cand.tolist()
        costs, dists = cost.tolist(), d.tolist()
        at = where.index(best)
        cur = self.current
        if cur is not None and cur != best and self._allowed(cur):
            if cur in where:
                c_cost, c_d = costs[where.index(cur)], dists[where.index(cur)]
            else:
                c_d_arr, c_cost_arr = self._costs(cur, zc)
                c_cost, c_d = float(c_cost_arr), float(c_d_arr)
            if c_cost <= costs[at] + self.hysteresis:
                return cur, c_d
        return best, dists[at]

    def select(self, speed: float, turn_rate: float) -> Selection:
        """The primitive for a command (speed m/s, turn rate rad/s: the command's order); finite input
        required."""
        return self.select_normalised(self.normalise(turn_rate, speed))

    def pin(self, index: int, z: np.ndarray) -> Selection:
        """Keep primitive `index` whatever the target (the closed loop found it best)."""
        self.current = index
        zc = np.clip(z, 0.0, 1.0)
        d = float(np.hypot(*(self.points[index] - zc)))
        return Selection(index, self.library.primitives[index], d, False, False)
