"""The object shapes of the synthetic planar scenes: dimensions drawn per object, a top-down
height profile, and the ground-truth grasps and "too wide" spans of each shape.

:func:`draw_shape` is the public entry: the scene generator
(:mod:`datamodules.geometry.planar_scenes`, whose docstring gives the ground-truth rule of every
shape) and the simulator's meshes (:mod:`zoo.sim.world`) draw their objects through it, so both
see the same dimensions for the same random stream.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

__all__ = ["SHAPES", "EXTRA_SHAPES", "HalfJaw", "draw_shape"]

SHAPES = ("box", "cylinder", "ellipse", "l_shape", "t_shape", "stick", "ring_handle")
EXTRA_SHAPES = ("arc", "wire")  # accepted in ``shapes``, not drawn by default

_HALF_PI = math.pi / 2
_TWO_PI = 2 * math.pi


# --------------------------------------------------------------------------------------------
# shapes (geometry in a local metric frame: u along the object's main axis, v at +90 degrees)
# --------------------------------------------------------------------------------------------
# A local grasp is (u, v, alpha, thickness, rotatable): centre, axis angle relative to u,
# thickness of the part between the fingers (metres), and whether turning it by 90 degrees
# surely makes it bad (used for "wrong angle" negatives).
HalfJaw = Callable[[float], float]


def _positions(rng: np.random.Generator, lo: float, hi: float, n: int) -> np.ndarray:
    """``n`` jittered, roughly even positions in ``[lo, hi]`` (empty if the range is empty)."""
    if hi < lo:
        return np.empty(0)
    if n <= 1 or hi - lo < 1e-9:
        return np.array([(lo + hi) / 2 + (hi - lo) / 2 * rng.uniform(-0.5, 0.5)])
    base = np.linspace(lo, hi, n)
    step = (hi - lo) / (n - 1)
    return np.clip(base + rng.uniform(-0.25, 0.25, n) * step, lo, hi)


class _Shape:
    name = ""
    top: float  # highest point above the table, metres
    radius: float  # bounding radius about the local origin, metres

    def render(self, u: np.ndarray, v: np.ndarray):  # -> (inside bool array, height array/scalar)
        raise NotImplementedError

    def grasps(self, rng: np.random.Generator, hj: HalfJaw) -> list[tuple]:
        raise NotImplementedError

    def spans(self) -> list[tuple]:
        """Long dimensions ``(u, v, alpha, thickness)`` - candidates for "too wide" negatives."""
        return []


class _Box(_Shape):
    name = "box"

    def __init__(self, rng, min_part):
        self.L = rng.uniform(0.04, 0.16)
        self.Wd = rng.uniform(max(0.02, min_part), max(min(0.08, self.L), min_part))
        self.top = rng.uniform(0.015, 0.12)
        self.radius = math.hypot(self.L, self.Wd) / 2

    def render(self, u, v):
        return (np.abs(u) <= self.L / 2) & (np.abs(v) <= self.Wd / 2), self.top

    def grasps(self, rng, hj):
        L, Wd = self.L, self.Wd
        out = [(u, 0.0, _HALF_PI, Wd, True)
               for u in _positions(rng, -L / 2 + hj(Wd), L / 2 - hj(Wd), int(rng.integers(3, 8)))]
        out += [(0.0, v, 0.0, L, True)
                for v in _positions(rng, -Wd / 2 + hj(L), Wd / 2 - hj(L), int(rng.integers(1, 4)))]
        return out

    def spans(self):
        return [(0.0, 0.0, 0.0, self.L)]


class _Cylinder(_Shape):
    name = "cylinder"

    def __init__(self, rng, min_part):
        self.standing = bool(rng.random() < 0.55)
        if self.standing:
            self.R = rng.uniform(0.015, 0.05)
            self.top = rng.uniform(0.03, 0.12)
            self.radius = self.R
        else:
            self.r = rng.uniform(max(0.0075, min_part / 2), 0.04)
            self.L = rng.uniform(max(0.06, 3 * self.r), 0.2)
            self.top = 2 * self.r
            self.radius = math.hypot(self.L / 2, self.r)

    def render(self, u, v):
        if self.standing:
            return u * u + v * v <= self.R * self.R, self.top
        r = self.r
        inside = (np.abs(u) <= self.L / 2) & (np.abs(v) <= r)
        return inside, r + np.sqrt(np.maximum(r * r - v * v, 0.0))

    def grasps(self, rng, hj):
        if self.standing:
            n = int(rng.integers(4, 9))
            angles = rng.uniform(0, math.pi / n) + np.arange(n) * (math.pi / n)
            return [(0.0, 0.0, a, 2 * self.R, False) for a in angles]
        d = 2 * self.r
        return [(u, 0.0, _HALF_PI, d, True)
                for u in _positions(rng, -self.L / 2 + hj(d), self.L / 2 - hj(d), int(rng.integers(4, 9)))]

    def spans(self):
        return [] if self.standing else [(0.0, 0.0, 0.0, self.L)]


class _Ellipse(_Shape):
    name = "ellipse"

    def __init__(self, rng, min_part):
        self.a = rng.uniform(0.03, 0.08)
        self.b = max(self.a * rng.uniform(0.4, 0.8), min_part / 2)
        self.top = rng.uniform(0.015, 0.06)
        self.radius = self.a

    def render(self, u, v):
        rho2 = (u / self.a) ** 2 + (v / self.b) ** 2
        return rho2 <= 1.0, self.top * (0.6 + 0.4 * np.sqrt(np.clip(1.0 - rho2, 0.0, 1.0)))

    def grasps(self, rng, hj):
        a, b = self.a, self.b
        lim = min(0.35 * a, a - hj(2 * b))
        out = [(u, 0.0, _HALF_PI, 2 * b * math.sqrt(max(1 - (u / a) ** 2, 0.0)), True)
               for u in _positions(rng, -lim, lim, int(rng.integers(3, 7)))]
        out.append((0.0, 0.0, 0.0, 2 * a, True))
        return out

    def spans(self):
        return [(0.0, 0.0, 0.0, 2 * self.a)]


class _LShape(_Shape):
    # shape coordinates p = u + ou, q = v + ov; arm A: [0, L1] x [0, tA], arm B: [0, tB] x [0, L2]
    name = "l_shape"

    def __init__(self, rng, min_part):
        self.L1, self.L2 = rng.uniform(0.07, 0.14, 2)
        self.tA, self.tB = np.maximum(rng.uniform(0.015, 0.035, 2), min_part)
        self.top = rng.uniform(0.015, 0.06)
        self.ou, self.ov = self.L1 / 2, self.L2 / 2
        self.radius = math.hypot(self.L1, self.L2) / 2

    def render(self, u, v):
        p, q = u + self.ou, v + self.ov
        a = (p >= 0) & (p <= self.L1) & (q >= 0) & (q <= self.tA)
        b = (p >= 0) & (p <= self.tB) & (q >= 0) & (q <= self.L2)
        return a | b, self.top

    def grasps(self, rng, hj):
        tA, tB, ou, ov = self.tA, self.tB, self.ou, self.ov
        out = [(p - ou, tA / 2 - ov, _HALF_PI, tA, True)
               for p in _positions(rng, tB + hj(tA) + 0.003, self.L1 - hj(tA), int(rng.integers(2, 6)))]
        out += [(tB / 2 - ou, q - ov, 0.0, tB, True)
                for q in _positions(rng, tA + hj(tB) + 0.003, self.L2 - hj(tB), int(rng.integers(2, 6)))]
        return out

    def spans(self):
        return [(self.L1 / 2 - self.ou, self.tA / 2 - self.ov, 0.0, self.L1),
                (self.tB / 2 - self.ou, self.L2 / 2 - self.ov, _HALF_PI, self.L2)]


class _TShape(_Shape):
    # shape coordinates p = u, q = v + ov; bar: |p| <= Lb/2, |q| <= tb/2; stem below the bar
    name = "t_shape"

    def __init__(self, rng, min_part):
        self.Lb = rng.uniform(0.10, 0.18)
        self.Ls = rng.uniform(0.05, 0.12)
        self.tb, self.ts = np.maximum(rng.uniform(0.015, 0.035, 2), min_part)
        self.top = rng.uniform(0.015, 0.06)
        self.ov = -self.Ls / 2
        self.radius = math.hypot(self.Lb / 2, (self.Ls + self.tb) / 2)

    def render(self, u, v):
        q = v + self.ov
        bar = (np.abs(u) <= self.Lb / 2) & (np.abs(q) <= self.tb / 2)
        stem = (np.abs(u) <= self.ts / 2) & (q >= -self.tb / 2 - self.Ls) & (q <= 0)
        return bar | stem, self.top

    def grasps(self, rng, hj):
        Lb, tb, ts, Ls, ov = self.Lb, self.tb, self.ts, self.Ls, self.ov
        hb, hs = hj(tb), hj(ts)
        out = []
        for sign in (-1.0, 1.0):
            for p in _positions(rng, ts / 2 + hb + 0.003, Lb / 2 - hb, int(rng.integers(1, 4))):
                out.append((sign * p, -ov, _HALF_PI, tb, True))
        out += [(0.0, q - ov, 0.0, ts, True)
                for q in _positions(rng, -tb / 2 - Ls + hs, -tb / 2 - hs - 0.003, int(rng.integers(2, 6)))]
        return out

    def spans(self):
        return [(0.0, -self.ov, 0.0, self.Lb)]


class _Stick(_Shape):
    name = "stick"

    def __init__(self, rng, min_part):
        self.L = rng.uniform(0.10, 0.22)
        self.d = rng.uniform(max(0.015, min_part), max(0.025, min_part))
        self.top = self.d
        self.radius = math.hypot(self.L / 2, self.d / 2)

    def render(self, u, v):
        r = self.d / 2
        inside = (np.abs(u) <= self.L / 2) & (np.abs(v) <= r)
        return inside, r + np.sqrt(np.maximum(r * r - v * v, 0.0))

    def grasps(self, rng, hj):
        d = self.d
        return [(u, 0.0, _HALF_PI, d, True)
                for u in _positions(rng, -self.L / 2 + hj(d), self.L / 2 - hj(d), int(rng.integers(4, 9)))]

    def spans(self):
        return [(0.0, 0.0, 0.0, self.L)]


class _RingHandle(_Shape):
    # a mug from above: ring wall (outer radius R, thickness t), inside bottom, handle bar along +u
    name = "ring_handle"

    def __init__(self, rng, min_part):
        self.R = rng.uniform(0.035, 0.055)
        self.t = rng.uniform(max(0.006, min_part), max(0.012, min_part))
        self.top = rng.uniform(0.07, 0.12)
        self.bottom = rng.uniform(0.005, 0.012)
        self.th = rng.uniform(max(0.008, min_part), max(0.015, min_part))
        self.p = rng.uniform(0.025, 0.04)
        self.hh = self.top * rng.uniform(0.6, 0.9)
        self.radius = self.R + self.p

    def render(self, u, v):
        R = self.R
        r2 = u * u + v * v
        ring = r2 <= R * R
        handle = (u >= 0) & (u <= R + self.p) & (np.abs(v) <= self.th / 2) & ~ring
        h = np.where(r2 <= (R - self.t) ** 2, self.bottom, self.top)
        h = np.where(handle, self.hh, h)
        return ring | handle, h

    def grasps(self, rng, hj):
        R, t, th, p = self.R, self.t, self.th, self.p
        us = _positions(rng, R + hj(th) + 0.002, R + p - hj(th), int(rng.integers(1, 3)))
        if us.size == 0:
            us = np.array([R + p / 2])
        out = [(u, 0.0, _HALF_PI, th, True) for u in us]
        n = int(rng.integers(4, 9))  # rim grasps, away from the handle (at angle 0)
        psi = 0.6 + (_TWO_PI - 1.2) * (np.arange(n) + rng.uniform(0.1, 0.9, n)) / n
        rc = R - t / 2
        out += [(rc * math.cos(a), rc * math.sin(a), a, t, True) for a in psi]
        n = int(rng.integers(2, 5))  # across the whole body, both fingers clear of the handle
        beta = 0.7 + (math.pi - 1.4) * (np.arange(n) + rng.uniform(0.1, 0.9, n)) / n
        out += [(0.0, 0.0, b, 2 * R, False) for b in beta]
        return out


class _Arc(_Shape):
    # an annular sector: centre-line radius Rc, thickness t, angular span phi, symmetric about +u;
    # the circle's centre sits at (-xm, 0) so that the local origin is mid-way along the bulge
    name = "arc"

    def __init__(self, rng, min_part):
        self.Rc = rng.uniform(0.045, 0.09)
        self.t = rng.uniform(max(0.012, min_part), max(0.025, min_part))
        self.phi = rng.uniform(1.0, 2.4)
        self.top = self.t
        half = self.phi / 2
        self.xm = self.Rc * (1 + math.cos(half)) / 2
        end = math.hypot(self.Rc * math.cos(half) - self.xm, self.Rc * math.sin(half))
        self.radius = max(end, self.Rc - self.xm) + self.t / 2 + 1e-3

    def render(self, u, v):
        p, q = u + self.xm, v
        rho = np.sqrt(p * p + q * q)
        r = self.t / 2
        inside = (np.abs(rho - self.Rc) <= r) & (np.abs(np.arctan2(q, p)) <= self.phi / 2)
        return inside, r + np.sqrt(np.maximum(r * r - (rho - self.Rc) ** 2, 0.0))

    def grasps(self, rng, hj):
        t, Rc = self.t, self.Rc
        lim = self.phi / 2 - (hj(t) + 0.002) / (Rc - t / 2)
        return [(Rc * math.cos(psi) - self.xm, Rc * math.sin(psi), psi, t, True)
                for psi in _positions(rng, -lim, lim, int(rng.integers(3, 8)))]


class _Wire(_Shape):
    name = "wire"

    def __init__(self, rng, min_part):
        self.L = rng.uniform(0.08, 0.2)
        self.d = rng.uniform(0.5 * min_part, min_part)
        self.top = rng.uniform(0.012, 0.022)
        self.radius = math.hypot(self.L / 2, self.d / 2)

    def render(self, u, v):
        return (np.abs(u) <= self.L / 2) & (np.abs(v) <= self.d / 2), self.top

    def grasps(self, rng, hj):
        d = self.d
        return [(u, 0.0, _HALF_PI, d, True)
                for u in _positions(rng, -self.L / 2 + hj(d), self.L / 2 - hj(d), int(rng.integers(4, 9)))]

    def spans(self):
        return [(0.0, 0.0, 0.0, self.L)]


_SHAPE_CLASSES = {c.name: c for c in (_Box, _Cylinder, _Ellipse, _LShape, _TShape, _Stick, _RingHandle, _Arc, _Wire)}
assert tuple(_SHAPE_CLASSES) == SHAPES + EXTRA_SHAPES


def draw_shape(name: str, rng: np.random.Generator, min_part: float = 0.006):
    """One object of shape ``name`` (of ``SHAPES + EXTRA_SHAPES``) with its dimensions drawn from
    ``rng`` exactly as the generator draws them; ``min_part`` is the thinnest part, metres.

    The object's attributes are its dimensions in metres in its local frame (``u`` along the main
    axis, ``v`` across it, table at height 0): every shape has ``top`` (highest point above the
    table) and ``radius`` (bounding radius about the local origin); the others are per shape, e.g.
    ``L`` and ``Wd`` for a box, ``R``, ``t``, ``bottom`` and the handle's ``p``, ``th``, ``hh`` for
    ``ring_handle``. The simulator builds its meshes from them (:mod:`zoo.sim.world`). An unknown
    ``name`` raises ``ValueError``.
    """
    if name not in _SHAPE_CLASSES:
        raise ValueError(f"unknown shape {name!r}; known: {', '.join(_SHAPE_CLASSES)}")
    return _SHAPE_CLASSES[name](rng, min_part)
