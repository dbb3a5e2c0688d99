"""Fixtures of the refine tests: tiny analytic shapes (exact geometry, seeded noise)."""

from __future__ import annotations

import types

import numpy as np
import pytest


def grid_plane(nx: int, ny: int, *, spacing: float = 0.1, origin=(0.0, 0.0, 0.0), u=(1.0, 0.0, 0.0),
               v=(0.0, 1.0, 0.0), jitter: float = 0.0, seed: int = 0) -> np.ndarray:
    """Points on a regular grid of the plane spanned by ``u`` and ``v`` (jittered in-plane)."""
    rng = np.random.default_rng(seed)
    s, t = np.meshgrid(np.arange(nx) * spacing, np.arange(ny) * spacing, indexing="ij")
    s = s.ravel() + rng.uniform(-jitter, jitter, s.size)
    t = t.ravel() + rng.uniform(-jitter, jitter, t.size)
    return np.asarray(origin) + s[:, None] * np.asarray(u) + t[:, None] * np.asarray(v)


def sphere(n: int, *, radius: float = 1.0, center=(0.0, 0.0, 0.0), seed: int = 0) -> np.ndarray:
    """Fibonacci-sphere points (near-uniform)."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5 ** 0.5) * i
    d = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)
    return np.asarray(center) + radius * d


def cylinder(n_around: int, n_up: int, *, radius: float = 1.0, height: float = 2.0) -> np.ndarray:
    """A vertical cylinder (axis z) sampled on a regular angle x height grid."""
    th, z = np.meshgrid(np.linspace(0, 2 * np.pi, n_around, endpoint=False), np.linspace(0, height, n_up),
                        indexing="ij")
    return np.stack([radius * np.cos(th).ravel(), radius * np.sin(th).ravel(), z.ravel()], axis=1)


def noise_blob(n: int, *, center=(0.0, 0.0, 0.0), radius: float = 0.5, seed: int = 0) -> np.ndarray:
    """Vegetation-like clutter: uniform points in a ball."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.asarray(center) + d * (radius * rng.random(n) ** (1 / 3))[:, None]


def floor_and_wall(n: int = 20, *, spacing: float = 0.1, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A horizontal floor (z = 0) meeting a vertical wall (y = y_max) at a sharp 90° edge.

    Returns the points and the ground-truth part (0 floor, 1 wall).
    """
    floor = grid_plane(n, n, spacing=spacing, jitter=0.2 * spacing, seed=seed)
    y_wall = (n - 1) * spacing + spacing
    wall = grid_plane(n, n, spacing=spacing, origin=(0.0, y_wall, spacing), u=(1.0, 0.0, 0.0), v=(0.0, 0.0, 1.0),
                      jitter=0.2 * spacing, seed=seed + 1)
    return np.concatenate([floor, wall]), np.repeat([0, 1], [len(floor), len(wall)])


@pytest.fixture
def shapes() -> types.SimpleNamespace:
    """The shape builders of this module."""
    return types.SimpleNamespace(grid_plane=grid_plane, sphere=sphere, cylinder=cylinder, noise_blob=noise_blob,
                                 floor_and_wall=floor_and_wall)
