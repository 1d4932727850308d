"""Pictures of the report: curves with ensemble bands, energies, force chains, a sample view.

Every function writes one PNG and returns its path. Engines are drawn alike everywhere: refdem in
blue (solid), YADE in orange (dashed).
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import EllipseCollection, LineCollection  # noqa: E402

from validation.metrics import loading_records  # noqa: E402

STYLE = {"ref": dict(color="tab:blue", ls="-", label="refdem"),
         "yade": dict(color="tab:orange", ls="--", label="YADE"),
         "yade_b": dict(color="tab:gray", ls=":", label="YADE (noise ensemble)")}
#: (x series, y series, x label, y label, x scale, y transform) per panel, by kind
PANELS = {
    "triaxial": (("strain_axial", "q", "axial strain ε1 [%]", "deviator q [Pa]"),
                 ("strain_axial", "strain_vol", "axial strain ε1 [%]", "volumetric strain εv [%] (contraction +)")),
    "shear": (("shear_strain", "stress_ratio", "u/h [%]", "T/N"),
              ("shear_strain", "height", "u/h [%]", "height change (h − h0)/h0 [%]")),
}
PANELS["biaxial"] = (("strain_axial", "q", "axial strain ε1 [%]", "deviator q [N/m]"), PANELS["triaxial"][1])
_PERCENT = {"strain_axial", "strain_vol", "shear_strain"}


def _save(fig, path: Path) -> Path:
    """Lay out, write the PNG and free the figure."""
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path

def _xy(series, xkey: str, ykey: str):
    s = loading_records(series)
    x = s[xkey].to_numpy(float)
    y = s[ykey].to_numpy(float)
    if ykey == "height":
        y = y / y[0] - 1.0
        return 100 * x, 100 * y
    return 100 * x, (100 * y if ykey in _PERCENT else y)


def band(curves, n: int = 200):
    """Mean and spread of curves [(x, y), ...] on a common grid up to the shortest x range.

    -> grid (n,), mean (n,), lo (n,), hi (n,) with lo/hi the envelope (min/max over members).
    """
    top = min(float(np.max(x)) for x, _ in curves)
    grid = np.linspace(0.0, top, n)
    ys = np.array([np.interp(grid, x, y) for x, y in curves])
    return grid, ys.mean(axis=0), ys.min(axis=0), ys.max(axis=0)


def plot_curves(kind: str, runs: dict[str, list], path: Path, title: str = "") -> Path:
    """Overlaid curves of each engine. ``runs``: {engine: [Results, ...]}, the first member the
    case's own seed (drawn as a line); with more members, a band (envelope) and the mean."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, (xk, yk, xl, yl) in zip(axes, PANELS[kind]):
        for engine, members in runs.items():
            st = STYLE.get(engine, dict(color="k", ls="-", label=engine))
            curves = [_xy(r.series, xk, yk) for r in members]
            if len(curves) > 1:
                grid, mean, lo, hi = band(curves)
                ax.fill_between(grid, lo, hi, color=st["color"], alpha=0.18, lw=0)
                ax.plot(grid, mean, color=st["color"], ls=st["ls"], lw=2,
                        label=f"{st['label']}: mean of {len(curves)} packings (band: min-max)")
            elif engine != "yade_b":
                x, y = curves[0]
                ax.plot(x, y, color=st["color"], ls=st["ls"], lw=1.5, label=st["label"])
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def plot_energies(results: dict, path: Path, title: str = "") -> Path:
    """Kinetic and elastic energy and friction dissipation against time, both engines."""
    fig, ax = plt.subplots(figsize=(7, 3.6))
    colors = {"kinetic_energy": "tab:green", "elastic_energy_normal": "tab:red", "friction_dissipation": "tab:purple"}
    for engine, res in results.items():
        s = res.series
        for key, c in colors.items():
            ax.plot(s["time"], s[key], color=c, ls=STYLE[engine]["ls"], label=f"{key} ({STYLE[engine]['label']})")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("energy [J]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, path)


def contact_forces(final: dict):
    """Sphere-sphere contacts of a final state: centres (C, 2, 3), |Fn| (C,), compression mask (C,).

    Compression is a positive overlap ``un`` (a cohesive bond in tension has un < 0)."""
    c, b = final["contacts"], final["bodies"]
    if not len(c.get("id1", ())):
        return np.zeros((0, 2, 3)), np.zeros(0), np.zeros(0, bool)
    ss = np.asarray(c["kind"]) == "sphere_sphere"
    i, j = np.asarray(c["id1"])[ss], np.asarray(c["id2"])[ss]
    pos = np.asarray(b["pos"])
    fn = np.linalg.norm(np.asarray(c["normal_force"])[ss], axis=1)
    comp = np.asarray(c["un"])[ss] > 0
    return np.stack([pos[i], pos[j]], axis=1), fn, comp


def plot_force_chains(finals: dict[str, dict], path: Path, title: str = "") -> Path:
    """The 2D sample's force chains (seed Fig. 11b), one panel per engine: a line between the
    centres of each contact, width proportional to |Fn|, compression red, tension blue."""
    fig, axes = plt.subplots(1, len(finals), figsize=(5.2 * len(finals), 5.2), squeeze=False)
    for ax, (engine, final) in zip(axes[0], finals.items()):
        b = final["bodies"]
        sph = np.asarray(b["radius"]) > 0
        pos, r = np.asarray(b["pos"])[sph], np.asarray(b["radius"])[sph]
        ax.add_collection(EllipseCollection(2 * r, 2 * r, np.zeros_like(r), units="xy", offsets=pos[:, :2],
                                            offset_transform=ax.transData, facecolors="none",
                                            edgecolors="0.75", linewidths=0.4))
        seg, fn, comp = contact_forces(final)
        if len(fn):
            width = 4.0 * fn / fn.max()
            colors = np.where(comp[:, None], [[0.8, 0.1, 0.1, 1.0]], [[0.1, 0.2, 0.9, 1.0]])
            ax.add_collection(LineCollection(seg[:, :, :2], linewidths=width, colors=colors))
        ax.set_xlim(pos[:, 0].min() - r.max(), pos[:, 0].max() + r.max())
        ax.set_ylim(pos[:, 1].min() - r.max(), pos[:, 1].max() + r.max())
        ax.set_aspect("equal")
        ax.set_title(f"{STYLE[engine]['label']}: {len(fn)} contacts, max |Fn| {fn.max() if len(fn) else 0:.3g} N",
                     fontsize=9)
        ax.set_xticks([]), ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def plot_sample_view(finals: dict[str, dict], path: Path, title: str = "", elevation: float = 25.0, azimuth: float = 35.0) -> Path:
    """An orthographic view of a 3D sample, one panel per engine: spheres drawn back to front
    (painter's order) as discs of their radius, shaded by depth and coloured by the sum of |Fn|
    of their contacts (the load they carry)."""
    fig, axes = plt.subplots(1, len(finals), figsize=(5.2 * len(finals), 5.0), squeeze=False)
    el, az = np.radians(elevation), np.radians(azimuth)
    # camera axes: view direction d (towards the viewer), right u, up w (y is up in the sample)
    d = np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
    u = np.cross([0.0, 1.0, 0.0], d)
    u /= np.linalg.norm(u)
    w = np.cross(d, u)
    for ax, (engine, final) in zip(axes[0], finals.items()):
        b = final["bodies"]
        radius = np.asarray(b["radius"])
        sph = np.flatnonzero(radius > 0)
        pos = np.asarray(b["pos"])
        load = np.zeros(len(radius))
        seg, fn, _ = contact_forces(final)
        if len(fn):
            c = final["contacts"]
            ss = np.asarray(c["kind"]) == "sphere_sphere"
            np.add.at(load, np.asarray(c["id1"])[ss], fn)
            np.add.at(load, np.asarray(c["id2"])[ss], fn)
        p, r, f = pos[sph], radius[sph], load[sph]
        depth = p @ d
        order = np.argsort(depth)
        xy = np.stack([p @ u, p @ w], axis=1)[order]
        shade = 0.55 + 0.45 * (depth[order] - depth.min()) / max(np.ptp(depth), 1e-300)
        cmap = plt.get_cmap("viridis")
        rgba = cmap(f[order] / max(f.max(), 1e-300))
        rgba[:, :3] *= shade[:, None]
        ax.add_collection(EllipseCollection(2 * r[order], 2 * r[order], np.zeros(len(r)), units="xy", offsets=xy,
                                            offset_transform=ax.transData, facecolors=rgba, edgecolors="k",
                                            linewidths=0.2))
        pad = r.max()
        ax.set_xlim(xy[:, 0].min() - pad, xy[:, 0].max() + pad)
        ax.set_ylim(xy[:, 1].min() - pad, xy[:, 1].max() + pad)
        ax.set_aspect("equal")
        ax.set_xticks([]), ax.set_yticks([])
        ax.set_title(f"{STYLE[engine]['label']}: {len(r)} spheres (colour: Σ|Fn|, max {f.max():.3g} N)", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)
