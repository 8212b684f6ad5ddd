"""``acrobat sweep --plot``: the distribution, the quantity against each varied key, and 2-D maps.

* ``distribution.png``: the histogram of the arrival error (cosim; log10 of rad) or of the
  closed-form terminal time T (closed_form);
* ``by_parameter.png``: that quantity against each varied number, one panel each (failed rows
  marked at the bottom in red);
* with exactly two grids (or lists of numbers) among the varied keys, ``map.png``: the quantity
  over the two (the worst over the samples of a point), and for closed_form ``region.png``: the
  closed form's case over the two (the regions of Figs. 3-5 of the paper, computed, not drawn).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["sweep_pictures"]


def _quantity(table, spec):
    if spec.kind == "cosim":
        return np.asarray(table.column("arrival_error").to_numpy(zero_copy_only=False), dtype=float), "arrival error (rad)"
    return np.asarray(table.column("T").to_numpy(zero_copy_only=False), dtype=float), "closed-form T (s)"


def sweep_pictures(table, spec, folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    y, label = _quantity(table, spec)
    ok = np.isfinite(y)
    paths = []

    fig, ax = plt.subplots(figsize=(6, 4))
    if spec.kind == "cosim":
        values = np.log10(np.maximum(y[ok], 1e-300))
        ax.set_xlabel("log10 arrival error (rad)")
    else:
        values = y[ok]
        ax.set_xlabel(label)
    if len(values):
        ax.hist(values, bins=min(60, max(5, int(np.sqrt(len(values))))), color="tab:blue")
    ax.set_ylabel("runs")
    ax.set_title(f"{int(ok.sum())} of {len(y)} runs ({len(y) - int(ok.sum())} without a value)")
    fig.tight_layout()
    paths.append(folder / "distribution.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    numeric = [n for n in spec.names if _numbers(table, n) is not None]
    if numeric:
        fig, axes = plt.subplots(1, len(numeric), figsize=(4 * len(numeric), 3.6), squeeze=False)
        for ax, name in zip(axes[0], numeric):
            x = _numbers(table, name)
            ax.plot(x[ok], y[ok], ".", ms=3, alpha=0.6)
            if (~ok).any() and ok.any():
                ax.plot(x[~ok], np.full((~ok).sum(), np.nanmin(y[ok])), "x", color="tab:red", ms=4, label="failed")
                ax.legend(loc="best", fontsize=8)
            if spec.kind == "cosim" and ok.any() and np.nanmin(y[ok]) > 0:
                ax.set_yscale("log")
            if len(x) and np.all(x > 0) and x.max() >= 100.0 * x.min():  # values over decades (noise levels, steps)
                ax.set_xscale("log")
            ax.set_xlabel(name)
            ax.set_ylabel(label)
        fig.tight_layout()
        paths.append(folder / "by_parameter.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)

    grids = [a for a in spec.axes if _numbers(table, a.name) is not None]
    if len(grids) == 2:
        gx, gy = grids
        xs, ys = np.asarray(gx.values, float), np.asarray(gy.values, float)
        ix = np.searchsorted(np.sort(xs), _numbers(table, gx.name))
        iy = np.searchsorted(np.sort(ys), _numbers(table, gy.name))
        grid = np.full((len(ys), len(xs)), np.nan)
        np.fmax.at(grid, (iy, ix), np.where(ok, y, np.nan))
        fig, ax = plt.subplots(figsize=(6, 4.8))
        finite = grid[np.isfinite(grid)]
        norm = None
        if spec.kind == "cosim" and len(finite) and finite.min() > 0 and finite.max() >= 100.0 * finite.min():
            from matplotlib.colors import LogNorm

            norm = LogNorm(finite.min(), finite.max())  # arrival errors over decades
        # cells at the grid's points in order, labelled with their values: a grid need not be evenly spaced
        mesh = ax.pcolormesh(np.arange(len(xs)), np.arange(len(ys)), grid, shading="nearest", norm=norm)
        fig.colorbar(mesh, ax=ax, label=label + (" (worst over samples)" if spec.samples > 1 else ""))
        _label_cells(ax.set_xticks, np.sort(xs))
        _label_cells(ax.set_yticks, np.sort(ys))
        ax.set_xlabel(gx.name)
        ax.set_ylabel(gy.name)
        fig.tight_layout()
        paths.append(folder / "map.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
        if spec.kind == "closed_form":
            from controller import CASES

            case = np.asarray(table.column("case").to_pylist(), dtype=object)
            code = np.array([CASES.index(c) if c in CASES else -1 for c in case], dtype=float)
            shift = table.column("k_shift").to_numpy(zero_copy_only=False).astype(float)
            region = np.full((len(ys), len(xs)), np.nan)
            region[iy, ix] = np.where(code >= 0, code + len(CASES) * np.minimum(np.nan_to_num(shift), 1), np.nan)
            fig, ax = plt.subplots(figsize=(6, 4.8))
            mesh = ax.pcolormesh(np.arange(len(xs)), np.arange(len(ys)), region, shading="nearest", cmap="tab10",
                                 vmin=-0.5, vmax=2 * len(CASES) - 0.5)
            _label_cells(ax.set_xticks, np.sort(xs))
            _label_cells(ax.set_yticks, np.sort(ys))
            bar = fig.colorbar(mesh, ax=ax, ticks=range(2 * len(CASES)))
            bar.ax.set_yticklabels([*CASES, *(f"{c}, shifted" for c in CASES)], fontsize=7)
            ax.set_xlabel(gx.name)
            ax.set_ylabel(gy.name)
            ax.set_title("closed-form case (Figs. 3-5 regions)")
            fig.tight_layout()
            paths.append(folder / "region.png")
            fig.savefig(paths[-1], dpi=110)
            plt.close(fig)
    return paths


def _label_cells(set_ticks, values, most: int = 9) -> None:
    """Ticks at (at most ``most``) cells of a map, labelled with the grid values there."""
    at = np.unique(np.linspace(0, len(values) - 1, min(most, len(values))).round().astype(int))
    set_ticks(at, [f"{values[i]:.4g}" for i in at])


def _numbers(table, name):
    import pyarrow as pa

    column = table.column(name)
    if pa.types.is_floating(column.type) or pa.types.is_integer(column.type):
        return np.asarray(column.to_numpy(zero_copy_only=False), dtype=float)
    return None
