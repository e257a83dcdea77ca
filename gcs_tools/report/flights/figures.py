"""The section's figures (PNG, matplotlib's Agg backend): the 3D paths, the u v w r and
x y z psi responses against the path, the stability tests' outputs, the fta-mpc estimate of the
faulted parameter(s) against the truth, and the margins against mission speed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcs_tools.report.flights.cases import CASES, CONTROLLERS


def _nearest_on_polyline(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """The nearest point of the polyline to each of the (N, 3) points."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    L2 = np.maximum((ab ** 2).sum(1), 1e-12)
    s = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(2) / L2[None], 0.0, 1.0)
    q = a[None] + s[..., None] * ab[None]
    d = ((p[:, None, :] - q) ** 2).sum(2)
    return q[np.arange(len(p)), d.argmin(1)]


COLORS = {"fta-mpc": "C0", "mpc": "C1", "oracle": "C2", "baseline": "C3", "hinf": "C4"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_3d(path: Path, poly: np.ndarray, runs: dict[str, dict], title: str) -> None:
    plt = _plt()
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(poly[:, 1], poly[:, 0], -poly[:, 2], "k--", lw=1, label="path")
    for ctrl, m in runs.items():
        tr = m.get("trace")
        if tr is None:
            continue
        lab = ctrl + (f" (crash {m['sim_s']:.0f} s)" if m["crashed"] else "")
        ax.plot(tr["pos"][:, 1], tr["pos"][:, 0], -tr["pos"][:, 2], color=COLORS.get(ctrl),
                lw=1.2, label=lab)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("height (m)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def fig_uvwr(path: Path, runs: dict[str, dict], title: str) -> None:
    plt = _plt()
    fig, axs = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
    names = (("u (ft/s)", 0, 0), ("v (ft/s)", 1, 1), ("w (ft/s)", 2, 2), ("r (rad/s)", 5, 3))
    for ax, (lab, iy, isp) in zip(axs, names, strict=True):
        for ctrl, m in runs.items():
            tr = m.get("trace")
            if tr is None:
                continue
            ax.plot(tr["t"], tr["y"][:, iy], color=COLORS.get(ctrl), lw=0.9, label=ctrl)
            ax.plot(tr["t"], tr["sp"][:, isp], color=COLORS.get(ctrl), lw=0.8, ls=":",
                    label=f"{ctrl} set point")
        ax.set_ylabel(lab)
    axs[0].legend(fontsize=7, ncol=3)
    axs[0].set_title(title)
    axs[-1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def fig_xyzpsi(path: Path, poly: np.ndarray, runs: dict[str, dict], title: str,
                u_too: bool = False) -> None:
    plt = _plt()
    n = 5 if u_too else 4
    fig, axs = plt.subplots(n, 1, figsize=(8, 2 * n), sharex=True)
    labs = ["x north (m)", "y east (m)", "height (m)", "psi (deg)"]
    ref_done = False
    for ctrl, m in runs.items():
        tr = m.get("trace")
        if tr is None:
            continue
        ref = _nearest_on_polyline(tr["pos"], poly)
        vals = [tr["pos"][:, 0], tr["pos"][:, 1], -tr["pos"][:, 2], np.degrees(tr["psi"])]
        refs = [ref[:, 0], ref[:, 1], -ref[:, 2], np.zeros(len(tr["t"]))]
        for k in range(4):
            axs[k].plot(tr["t"], vals[k], color=COLORS.get(ctrl), lw=0.9, label=ctrl)
            axs[k].plot(tr["t"], refs[k], color=COLORS.get(ctrl), lw=0.7, ls=":",
                        label=None if ref_done else "reference (nearest path point)")
        if u_too:
            axs[4].plot(tr["t"], tr["y"][:, 0], color=COLORS.get(ctrl), lw=0.9, label=ctrl)
            axs[4].plot(tr["t"], tr["sp"][:, 0], color=COLORS.get(ctrl), lw=0.7, ls=":")
        ref_done = True
    for ax, lab in zip(axs, labs + ["u (ft/s)"], strict=False):
        ax.set_ylabel(lab)
    axs[0].legend(fontsize=7, ncol=2)
    axs[0].set_title(title)
    axs[-1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def fig_stability(path: Path, runs: dict[str, dict]) -> None:
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(11, 4))
    for i, (name, m) in enumerate(runs.items()):
        tr = m["trace"]
        axs[0].semilogy(tr["t"], np.maximum(np.linalg.norm(tr["y"], axis=1), 1e-4),
                        color=f"C{i}", label=name)
        for k, lab in enumerate(("u", "v", "w", "p", "q", "r")):
            axs[1].plot(tr["t"], tr["y"][:, k], color=f"C{i}", lw=0.6,
                        label=name if k == 0 else None)
            del lab
    axs[0].set_title("output norm |[u v w p q r]| (ft/s, rad/s)")
    axs[1].set_title("the six outputs")
    for ax in axs:
        ax.set_xlabel("t (s)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _truth_series(case: int, name: str, t: np.ndarray, value: float, at_s: float,
                  nominal) -> np.ndarray:
    nom = getattr(nominal, name)
    faulted = nom * value if CASES[case]["param"] == "col" else value
    return np.where(t >= at_s, faulted, nom)


def fig_theta(path: Path, case: int, m: dict, at_s: float, value: float) -> None:
    from autopilot.lib import model

    plt = _plt()
    tr = m["trace"]
    show = CASES[case]["show"]
    nominal = model.load("hover")
    fig, axs = plt.subplots(len(show), 1, figsize=(8, 3 * len(show)), squeeze=False)
    for ax, n in zip(axs[:, 0], show, strict=True):
        i = tr["theta_names"].index(n)
        est, sd = tr["theta"][:, i], tr["theta_std"][:, i]
        ax.fill_between(tr["t"], est - 2 * sd, est + 2 * sd, color="C0", alpha=0.25,
                        label="2 sigma")
        ax.plot(tr["t"], est, "C0", label=f"{n} estimate")
        ax.plot(tr["t"], _truth_series(case, n, tr["t"], value, at_s, nominal), "k--",
                label="truth")
        lo, hi = np.nanpercentile(np.r_[est, _truth_series(case, n, tr["t"], value, at_s,
                                                           nominal)], [1, 99])
        pad = 0.3 * (hi - lo + 1e-3)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(n)
        ax.legend(fontsize=8)
    axs[0, 0].set_title(f"fault case {case}: fta-mpc estimate, 2-sigma band, truth")
    axs[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def fig_margins(path: Path, margins: list[dict], speeds) -> None:
    plt = _plt()
    from matplotlib.ticker import NullLocator
    fig, axs = plt.subplots(2, 2, figsize=(11, 8))
    for ax, case in zip(axs.ravel(), CASES, strict=True):
        for ctrl in CONTROLLERS:
            rows = sorted((r for r in margins if r["case"] == case and r["controller"] == ctrl),
                          key=lambda r: r["speed_mps"])
            if not rows:
                continue
            off = {"fta-mpc": -0.03, "mpc": 0.0, "oracle": 0.03}[ctrl]  # side by side
            sp = [r["speed_mps"] * (1 + off) for r in rows]
            ax.plot(sp, [r["margin"] for r in rows], "o-", color=COLORS[ctrl],
                    label=f"{ctrl} (survived; bar: to the first failure)")
            for x, r in zip(sp, rows, strict=True):
                if r.get("bad_verified"):
                    ax.plot([x, x], [r["margin"], r["bracket_bad"]], color=COLORS[ctrl], lw=3,
                            alpha=0.35)
        ax.axhline(CASES[case]["diss"], color="k", ls="--", lw=0.8, label="dissertation")
        if CASES[case]["log"]:
            ax.set_yscale("log")
            ax.invert_yaxis()  # a smaller factor is a larger fault
        ax.set_title(f"case {case}: {CASES[case]['label']}")
        ax.set_xlabel("mission speed (m/s)")
        ax.set_xscale("log")
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xticks(list(speeds) or [1.0])
        ax.set_xticklabels([f"{s:g}" for s in speeds] or ["1"])
        ax.set_ylabel("largest fault survived")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)



def fig_xu_sweep(path: Path, rows: list[dict]) -> None:
    """Dissertation 6.3 swept: rms path error against Xu per controller, a failed run (crash or
    off the path) marked x at its rms until then."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for c in dict.fromkeys(r["controller"] for r in rows):
        rs = sorted((r for r in rows if r["controller"] == c), key=lambda r: r["xu"])
        ax.plot([r["xu"] for r in rs], [r["rms_path_error_m"] for r in rs], "-",
                color=COLORS.get(c), lw=1, label=c)
        for r in rs:
            ax.plot(r["xu"], r["rms_path_error_m"], "o" if r["survived"] else "x",
                    color=COLORS.get(c), ms=7 if r["survived"] else 9)
    ax.set_xlabel("Xu after the fault (1/s); nominal -0.0505")
    ax.set_ylabel("rms path error (m)")
    ax.set_yscale("log")
    ax.set_title("passive robustness against Xu: o held, x failed (crash or 5 m off the path)")
    ax.title.set_fontsize(9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
