"""Genome layouts as data: which gait parameters are free, how one gene drives several joints, and the
non-destructive upgrade between layouts (docs/gait.md).

A gene lives in [0, 1] and maps linearly to a physical range. Parameters no gene drives keep the
layout's fixed values. Upgrading copies values so that the phenotype (every setpoint) is identical.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from dyretkit.errors import UserError
from dyretkit.gait.spline import PARAMS, default_params
from dyretkit.robot.metadata import RobotMeta, load_meta
from dyretkit.userdata import finite_range

# Amplitude ranges per joint type (rad), from the sampling study in docs/sampling-study.md. Signed, so that a
# gait can step backwards as well as forwards; the rest pose +- the range stays inside the joint limits.
AMPLITUDE_RANGE = {"j0": (-0.25, 0.25), "j1": (-0.5, 0.5), "j2": (-0.35, 0.35)}


@dataclass(frozen=True)
class Gene:
    """One free value: drives `param` of every joint in `joints`, mapped from [0, 1] onto `range`."""

    param: str
    joints: tuple[str, ...]
    range: tuple[float, float]

    def physical(self, g: np.ndarray) -> np.ndarray:
        """Genes in [0, 1] to the parameter's value in its range: evolution works on the unit cube, the spline
        on physical values."""
        lo, hi = self.range
        return lo + g * (hi - lo)

    def unit(self, value: float) -> float:
        """The inverse of `physical`: where a parameter value sits in this gene's range (for upgrades and for
        genes given by value)."""
        lo, hi = self.range
        return (value - lo) / (hi - lo)


@dataclass(frozen=True)
class Layout:
    """A genome layout: which spline parameters of which joints each gene drives, and the values of the rest;
    the paper's simple/medium/complex layouts are built in, and upgrades map genes from one to the next."""

    name: str
    genes: tuple[Gene, ...]
    fixed: np.ndarray = field(repr=False)  # (5, 12) values of the parameters no gene drives
    joints: tuple[str, ...] = field(repr=False, default=())

    @property
    def size(self) -> int:
        """Number of genes: the genome length MAP-Elites mutates."""
        return len(self.genes)

    def _index(self) -> list[tuple[int, np.ndarray]]:
        return [(PARAMS.index(g.param), np.array([self.joints.index(j) for j in g.joints])) for g in self.genes]

    def params(self, genes: np.ndarray) -> np.ndarray:
        """Genes (n, k) or (k,) in [0, 1] -> full gait parameters (n, 5, 12) or (5, 12)."""
        genes = np.asarray(genes, dtype=np.float64)
        single = genes.ndim == 1
        g2 = np.atleast_2d(genes)
        if g2.shape[1] != self.size:
            raise UserError(f"layout '{self.name}' takes {self.size} genes, got {g2.shape[1]}")
        out = np.broadcast_to(self.fixed, (g2.shape[0], *self.fixed.shape)).copy()
        for k, (gene, (row, cols)) in enumerate(zip(self.genes, self._index(), strict=True)):
            out[:, row, cols] = gene.physical(g2[:, k])[:, None]
        return out[0] if single else out

    def check_genes(self, genes: np.ndarray, where: str = "genes") -> np.ndarray:
        """Genes as a float array, refused in one line when the count, finiteness or [0, 1] range is wrong:
        genes come from the command line and from files."""
        g = np.asarray(genes, dtype=np.float64)
        if g.shape[-1] != self.size:
            raise UserError(f"{where}: layout '{self.name}' takes {self.size} genes, got {g.shape[-1]}")
        if not np.all(np.isfinite(g)):
            raise UserError(f"{where}: genes must be finite numbers (got NaN or Inf)")
        if np.any(g < 0.0) or np.any(g > 1.0):
            raise UserError(f"{where}: genes must lie in [0, 1]")
        return g

    def describe(self) -> list[dict]:
        """The genes as config data (param, joints, range): what a run directory records, so the layout can be
        rebuilt without the code that defined it."""
        return [{"param": g.param, "joints": list(g.joints), "range": list(g.range)} for g in self.genes]


def _amp_gene(joints: list[str]) -> Gene:
    kinds = {j.split("_")[1] for j in joints}
    if len(kinds) != 1:
        raise ValueError("an amplitude gene drives joints of one type")
    return Gene("amplitude", tuple(joints), AMPLITUDE_RANGE[kinds.pop()])


def _fixed(meta: RobotMeta) -> np.ndarray:
    return default_params(meta.rest_pose, meta.legs)


def builtin_layout(name: str, meta: RobotMeta | None = None) -> Layout:
    """The paper's layouts: simple (3 genes), medium (6), complex (12). Amplitudes only."""
    meta = meta or load_meta()
    legs = meta.legs
    if name == "simple":
        groups = [[f"{leg}_j{k}" for leg in legs] for k in range(3)]
    elif name == "medium":
        left = [leg for leg in legs if meta.side[leg] == "left"]
        right = [leg for leg in legs if meta.side[leg] == "right"]
        groups = [[f"{leg}_j{k}" for leg in side] for side in (left, right) for k in range(3)]
    elif name == "complex":
        groups = [[j] for j in meta.joints]
    else:
        raise UserError(f"unknown layout '{name}' (known: simple, medium, complex)")
    return Layout(name, tuple(_amp_gene(g) for g in groups), _fixed(meta), meta.joints)


def layout_from_spec(name: str, spec: Sequence[object], meta: RobotMeta | None = None,
                     fixed: dict | None = None, where: str = "layout") -> Layout:
    """A layout from config data: genes as {param, joints, range}; `fixed` overrides default values
    (e.g. {period: 1.2}). Lets a config free phase, duty, offset or period as well as amplitude. `spec`
    is what a user wrote (any item may be wrong): each gene is checked and refused in one line."""
    meta = meta or load_meta()
    base = _fixed(meta)
    for key, value in (fixed or {}).items():
        if key not in PARAMS:
            raise UserError(f"{where}: unknown gait parameter '{key}' (known: {', '.join(PARAMS)})")
        base[PARAMS.index(key)] = float(value)
    genes: list[Gene] = []
    for i, g in enumerate(spec):
        w = f"{where}.genes[{i}]"
        if not isinstance(g, dict) or set(g) - {"param", "joints", "range"}:
            raise UserError(f"{w}: expected keys param, joints, range")
        param = g.get("param")
        if param not in PARAMS:
            raise UserError(f"{w}: unknown gait parameter '{param}'")
        joints = g.get("joints")
        if not joints or not isinstance(joints, list) or any(j not in meta.joints for j in joints):
            raise UserError(f"{w}: joints must be a non-empty list of {', '.join(meta.joints)}")
        rng = finite_range(g.get("range"))
        if rng is None:
            raise UserError(f"{w}: range must be [low, high] (finite numbers) with low < high")
        if param == "duty" and not (rng[0] > 0 and rng[1] < 1):
            raise UserError(f"{w}: a duty range must lie inside (0, 1)")
        if param == "period" and rng[0] <= 0:
            raise UserError(f"{w}: a period range must be positive")
        genes.append(Gene(param, tuple(joints), rng))
    return Layout(name, tuple(genes), base, meta.joints)


def upgrade_genes(src: Layout, dst: Layout, genes: np.ndarray) -> np.ndarray:
    """Map genomes (n, k_src) of `src` into `dst` with an identical phenotype.

    A dst gene whose parameter and joints a src gene covers with the same range copies that gene value
    exactly (so setpoints stay bit-identical); otherwise the dst gene is solved from the phenotype. A
    phenotype dst cannot express (joints that src moves differently, a value outside dst's range) is an
    error: that upgrade would change behaviour already in the archive.
    """
    single = np.ndim(genes) == 1
    genes = np.atleast_2d(np.asarray(genes, dtype=np.float64))
    pheno = src.params(genes)  # (n, 5, 12)
    out = np.empty((genes.shape[0], dst.size))
    for k, gene in enumerate(dst.genes):
        row = PARAMS.index(gene.param)
        cols = [dst.joints.index(j) for j in gene.joints]
        exact = [s for s, sg in enumerate(src.genes)
                 if sg.param == gene.param and set(gene.joints) <= set(sg.joints) and sg.range == gene.range]
        if exact:
            out[:, k] = genes[:, exact[0]]
            continue
        vals = pheno[:, row, cols]
        if not np.all(vals == vals[:, :1]):
            raise UserError(f"cannot upgrade {src.name} -> {dst.name}: gene {k} ties joints that "
                            f"{src.name} drives differently")
        u = (vals[:, 0] - gene.range[0]) / (gene.range[1] - gene.range[0])
        if np.any(u < 0) or np.any(u > 1):
            raise UserError(f"cannot upgrade {src.name} -> {dst.name}: gene {k} value outside its range")
        out[:, k] = u
    if not np.array_equal(dst.params(out), pheno):
        raise UserError(f"cannot upgrade {src.name} -> {dst.name} without changing the phenotype")
    return out[0] if single else out
