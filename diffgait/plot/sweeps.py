"""A sweep's objective map (``sweep_map``)."""

from __future__ import annotations

import numpy as np

from diffgait.plot._base import _pyplot, check_figure_path, save_figure

__all__ = ["sweep_map"]


def _sweep_map_axes(fig, ax, mappable, label, cols, xn, yn, best):
    """Colour bar, axis names and the best point's star on a two-parameter objective map."""
    fig.colorbar(mappable, ax=ax, label=label)
    ax.set_xlabel(xn)
    ax.set_ylabel(yn)
    if best is not None:
        ax.plot(cols[xn][best], cols[yn][best], marker="*", color="red", markersize=14, linestyle="none",
                label="best")
        ax.legend(loc="upper right")


def sweep_map(result, path, *, title: str | None = None) -> None:
    """Write a figure (png, jpg, svg or pdf, by the suffix) of the objective over the sweep's first two varying axes.

    A grid gives a heat map (best over the other axes and the harmonic groups), one varying
    axis a line per harmonic count, a random sample a scatter coloured by the objective.
    The best point is marked.
    """
    check_figure_path(path)
    plt = _pyplot()

    space = result.meta["space"]
    cols = result.columns
    obj = cols["objective"]
    unit = result.meta.get("objective_unit", "")
    label = result.meta.get("objective_name", "objective") + (f" ({unit})" if unit else "")
    varying = [n for n, v in space["axes"].items() if len(set(v)) > 1 or space["random"]]
    if space["random"]:
        varying = [n for n in space["axes"] if space["axes"][n] and min(space["axes"][n]) < max(space["axes"][n])]
    best = int(np.nanargmax(obj)) if np.any(np.isfinite(obj)) else None
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=120)
    if len(varying) >= 2 and not space["random"]:
        xn, yn = varying[0], varying[1]
        xv, yv = np.unique(space["axes"][xn]), np.unique(space["axes"][yn])  # sorted: a grid may run downward
        xi = np.searchsorted(xv, cols[xn])
        yi = np.searchsorted(yv, cols[yn])
        grid = np.full((len(yv), len(xv)), -np.inf)
        np.maximum.at(grid, (yi, xi), np.where(np.isnan(obj), -np.inf, obj))
        grid[np.isneginf(grid)] = np.nan
        _sweep_map_axes(fig, ax, ax.pcolormesh(_cell_edges(xv), _cell_edges(yv), grid, shading="flat", cmap="viridis"),
                  label, cols, xn, yn, best)
    elif len(varying) >= 2:
        xn, yn = varying[0], varying[1]
        _sweep_map_axes(fig, ax, ax.scatter(cols[xn], cols[yn], c=obj, s=8, cmap="viridis"), label, cols, xn, yn, best)
    else:
        xn = varying[0] if varying else ("harmonics" if "harmonics" in cols else "index")
        hs = np.unique(cols["harmonics"]) if "harmonics" in cols and xn != "harmonics" else [None]
        for h in hs:
            sel = np.ones(len(obj), bool) if h is None else cols["harmonics"] == h
            order = np.argsort(cols[xn][sel], kind="stable")
            ax.plot(cols[xn][sel][order], obj[sel][order], marker=".",
                    label=None if h is None else f"{int(h)} harmonic{'s' if int(h) != 1 else ''}")
        if best is not None:
            ax.plot(cols[xn][best], obj[best], marker="*", color="red", markersize=14, linestyle="none", label="best")
        ax.set_xlabel(xn)
        ax.set_ylabel(label)
        ax.legend(loc="best")
    hidden = varying[2:] if not space["random"] else []
    if space.get("harmonics") and len(space["harmonics"]) > 1 and len(varying) >= 2 and not space["random"]:
        hidden.append("harmonics " + ", ".join(str(h) for h in space["harmonics"]))
    note = f"\neach cell: the best over {'; '.join(hidden)}" if hidden else ""
    ax.set_title(title or f"{space['preset']}: {result.meta.get('objective_name', 'objective')} over "
                          f"{space['n_points']} points{note}", fontsize=11)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def _cell_edges(v: np.ndarray) -> np.ndarray:
    if len(v) == 1:
        return np.asarray([v[0] - 0.5, v[0] + 0.5])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])
