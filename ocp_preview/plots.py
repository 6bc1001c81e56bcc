"""Figures of the paper (Figs. 2-5) and of the studies, written to files (matplotlib Agg).

matplotlib is imported on first use (``pyplot()``; ``from ocp_preview.plots import plt`` also
works): a broken matplotlib set-up (e.g. ``MPLBACKEND=nonsense``) then fails only the figures, as
one ``FigureError`` line, after a study has written its results.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ocp_preview.errors import OcpPreviewError
from ocp_preview.io import atomic_write


class FigureError(OcpPreviewError):
    """matplotlib cannot be set up: no figure can be drawn (the results are written before)."""


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (files only), or ``FigureError`` in one line."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except (ImportError, ValueError, RuntimeError) as exc:
        raise FigureError(f"figures not written: cannot set up matplotlib ({' '.join(str(exc).split())[:200]})"
                          ) from None
    return plt


def __getattr__(name: str) -> Any:  # ``from ocp_preview.plots import plt``
    if name == "plt":
        return pyplot()
    raise AttributeError(name)

STYLE = {"C1": ("k", "-", None), "C2": ("tab:blue", "-", "o"), "C3": ("tab:red", "-", "+"),
         "C4": ("tab:green", "-", "x"), "C1-wp1e7": ("0.5", "--", None), "C2-wp1e7": ("tab:cyan", "--", None)}


def _style(name: str) -> dict:
    color, ls, marker = STYLE.get(name, (None, "-", None))
    return {"color": color, "linestyle": ls, "marker": marker, "markevery": 40, "markersize": 5}


def save_figure(fig: Any, path: str | os.PathLike) -> Path:
    """Lay out, write (120 dpi, folders created; ``ocp_preview.io.atomic_write``: checked path, no
    partial file) and close a figure; returns the path. The format follows the file's suffix."""
    p = Path(path)
    try:
        fig.tight_layout()
        return atomic_write(p, lambda fh: fig.savefig(fh, dpi=120, format=p.suffix.lstrip(".") or "png"))
    finally:
        pyplot().close(fig)


def fig2_cumulated_errors(t_s: np.ndarray, hand_path: Mapping[str, np.ndarray], hand_ref: np.ndarray,
                          hand_norm: Mapping[str, np.ndarray], balance_norm: Mapping[str, np.ndarray],
                          path: str | os.PathLike) -> Path:
    """Fig. 2: hand path (top view) and normalised cumulated hand and balance errors."""
    plt = pyplot()
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    ax[0].plot(hand_ref[:, 0], hand_ref[:, 1], color="0.7", lw=3, label="reference")
    for name, e in hand_path.items():
        ax[0].plot(e[:, 0], e[:, 1], label=name, **_style(name))
    ax[0].set(xlabel="x (m)", ylabel="y (m)", title="right hand path (top view)")
    ax[0].axis("equal")
    for a, data, title in ((ax[1], hand_norm, "hand"), (ax[2], balance_norm, "balance (ZMP)")):
        for name, v in data.items():
            a.plot(t_s, v, label=name, **_style(name))
        a.set(xlabel="t (s)", ylabel="normalised cumulated error", title=title)
        a.grid(alpha=0.3)
    ax[2].legend()
    return save_figure(fig, path)


def fig3_hand_force(t_s: np.ndarray, force_n: np.ndarray, path: str | os.PathLike) -> Path:
    """Fig. 3: external force on the hand, longitudinal (x) and lateral (y)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(t_s, force_n[:, 0], label="longitudinal F_x")
    ax.plot(t_s, force_n[:, 1], label="lateral F_y")
    ax.set(xlabel="t (s)", ylabel="force (N)", title="external force on the right hand")
    ax.grid(alpha=0.3)
    ax.legend()
    return save_figure(fig, path)


def fig4_gains(t_s: np.ndarray, k_s2: Mapping[str, np.ndarray], c_s1: Mapping[str, np.ndarray],
               kbar_s2: float, path: str | os.PathLike) -> Path:
    """Fig. 4: applied stiffness K and damping C per controller."""
    plt = pyplot()
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for name in k_s2:
        ax[0].plot(t_s, k_s2[name], label=name, **_style(name))
        ax[1].plot(t_s, c_s1[name], label=name, **_style(name))
    ax[0].axhline(kbar_s2, color="0.6", lw=0.8)
    ax[0].set(ylabel="K (1/s^2)", title="hand impedance applied")
    ax[1].set(xlabel="t (s)", ylabel="C (1/s)")
    for a in ax:
        a.grid(alpha=0.3)
    ax[0].legend(ncol=3)
    return save_figure(fig, path)


def fig5_lateral_zmp(t_s: np.ndarray, zmp_y: Mapping[str, np.ndarray], zmp_ref_y: np.ndarray,
                     support_y: np.ndarray, path: str | os.PathLike,
                     events_s: Sequence[float] = ()) -> Path:
    """Fig. 5: lateral ZMP with its reference and the support polygon's lateral limits."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.fill_between(t_s, support_y[:, 0], support_y[:, 1], color="0.9", label="support polygon")
    ax.plot(t_s, zmp_ref_y, color="0.5", lw=2, label="p_bar_y")
    for name, y in zmp_y.items():
        ax.plot(t_s, y, label=name, **_style(name))
    for tc in events_s:
        ax.axvline(tc, color="tab:orange", lw=0.8, ls=":")
    ax.set(xlabel="t (s)", ylabel="lateral ZMP y (m)", title="lateral ZMP")
    ax.grid(alpha=0.3)
    ax.legend(ncol=4, fontsize=8)
    return save_figure(fig, path)


def line_plot(x: np.ndarray, series: Mapping[str, np.ndarray], xlabel: str, ylabel: str, title: str,
              path: str | os.PathLike) -> Path:
    """A generic multi-series line plot for studies."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, y in series.items():
        ax.plot(x, y, marker="o", label=name)
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    ax.grid(alpha=0.3)
    ax.legend()
    return save_figure(fig, path)
