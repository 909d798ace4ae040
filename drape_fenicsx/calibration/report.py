"""Outputs of a calibration besides the card (``card``): the JSON report and fit plots (PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drape_fenicsx import jsonio


# ----------------------------------------------------------------------------- JSON
def write_json(path, data: dict):
    Path(path).write_text(jsonio.dumps(data, indent=2))


# ----------------------------------------------------------------------------- plots
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_fit(problem, result, path, title: str = "calibration", x_fine=None, fine_model=None):
    """Measured points, fitted curve with its 95 % band, and residuals, per dataset."""
    plt = _plt()
    n = len(problem.datasets)
    fig, axes = plt.subplots(2, n, figsize=(6.5 * n, 6.5), squeeze=False,
                             gridspec_kw={"height_ratios": [3, 1]}, sharex="col")
    band = 1.96 * result.prediction_std()
    for j, (d, sl, st) in enumerate(zip(problem.datasets, problem.slices, result.dataset_stats)):
        ax, axr = axes[0, j], axes[1, j]
        o = np.argsort(d.x)
        f = result.predictions[sl]
        ax.plot(d.x, d.y, "o", ms=3.5, color="0.35", label="measured")
        ax.plot(d.x[o], f[o], "-", color="C3", label=f"fit: R$^2$ = {st['r2']:.4f}, RMS = {st['rms']:.3g}")
        ax.fill_between(d.x[o], (f - band[sl])[o], (f + band[sl])[o], color="C3", alpha=0.25,
                        label="95 % band (parameter uncertainty)")
        if d.sigma is not None:
            ax.errorbar(d.x, d.y, yerr=d.sigma, fmt="none", ecolor="0.6", elinewidth=0.7)
        ax.set_ylabel(d.y_label)
        ax.legend(fontsize=7, loc="upper left")
        ax.set_title(f"{title}: {d.name}", fontsize=10)
        axr.axhline(0.0, color="k", lw=0.7)
        axr.plot(d.x, d.y - f, "o", ms=3)
        axr.set_xlabel(d.x_label)
        axr.set_ylabel("measured - fit")
    sources = [d.source for d in problem.datasets if d.source]
    if sources:
        import textwrap

        note = "data: " + "; ".join(sources)
        fig.text(0.01, 0.005, "\n".join(textwrap.wrap(note, 140)), fontsize=6, va="bottom")
        fig.tight_layout(rect=(0, 0.05, 1, 1))
    else:
        fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_correlation(result, path, title: str = "parameter correlation"):
    plt = _plt()
    k = len(result.names)
    fig, ax = plt.subplots(figsize=(1.0 + 0.55 * k + 1.5, 1.0 + 0.55 * k))
    im = ax.imshow(np.nan_to_num(result.correlation), vmin=-1, vmax=1, cmap="RdBu_r")
    ax.set_xticks(range(k), result.names, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(k), result.names, fontsize=7)
    if k <= 14:
        for i in range(k):
            for j in range(k):
                ax.text(j, i, f"{result.correlation[i, j]:.2f}", ha="center", va="center", fontsize=6)
    fig.colorbar(im, ax=ax, shrink=0.8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def shear_law_band(shear, result, gamma_deg):
    """tau(gamma) of the fitted law and its standard uncertainty (linearised).

    The shear parameters come first in the parameter vector (nuisance parameters such as a
    force offset follow them).
    """
    k = len(shear.parameters)
    g = np.radians(np.asarray(gamma_deg, dtype=float))
    tau, std, _ = result.propagate(lambda p: shear.stress(np.asarray(p)[:k], g))
    return tau, std


def plot_shear_law(shear, result, path, gamma_max_deg: float, reference=None, title="fitted shear law"):
    """tau(gamma) with a 95 % band; ``reference``: optional (label, gamma_deg, tau) to overlay."""
    plt = _plt()
    gd = np.linspace(0.0, gamma_max_deg, 200)
    tau, std = shear_law_band(shear, result, gd)
    fig, ax = plt.subplots(figsize=(6, 4.2))
    ax.plot(gd, tau, "C3", label="fitted tau(gamma)")
    ax.fill_between(gd, tau - 1.96 * std, tau + 1.96 * std, color="C3", alpha=0.25, label="95 % band")
    if reference is not None:
        lab, rg, rt = reference
        ax.plot(rg, rt, "k--", label=lab)
    ax.set_xlabel("shear angle (deg)")
    ax.set_ylabel("shear stress resultant tau (N/mm)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
