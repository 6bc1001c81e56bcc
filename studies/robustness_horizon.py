"""Study: how the preview horizon N and the control period dt change C2, C3, C4.

Two sweeps on the reduced loop: N at dt = 0.01 s, and dt at the default preview length
N dt = 1.5 s (so N = 1.5 / dt). The scenario's dt is the control and preview period; the gain
bound C_max follows C dt <= 1 (Eq. 10). Errors are normalised by C1 at the default N = 150,
dt = 0.01 s. docs/formulation.md section 6 measured C4 unstable at N = 100 (w_p / w_ph = 1e7): this
study maps where it holds. ``--constraints off on`` runs every case also with the hard
ZMP-in-support and terminal DCM constraints in the previews (margin 5 mm): does the terminal
capturability condition remove the divergence at short horizons? Each row reports the smallest
distance of the measured ZMP to the real support, the samples outside it, the previews that failed,
were infeasible, and the fallbacks applied. Each case is written as it finishes (``--resume``).

The fast solver compiles one oracle per horizon (tens of seconds each, cached on disk), so the
``--quick`` form defaults to IPOPT.

    ocp-preview study horizon --quick --out out/horizon
    ocp-preview study horizon --constraints off on --horizons 50 100 150 --periods 0.01 --plant dart
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ocp_preview.argparsing import positive_float, positive_int
from ocp_preview.io import write_json_atomic
from ocp_preview.studies.robustness_common import (
    add_constraints_option,
    base_parser,
    case_params,
    code_state,
    fell,
    metric,
    robot_params,
    scenario_for,
    sweep,
)
from ocp_preview.sweeps import Case

CONTROLLERS = ("C2", "C3", "C4")
HORIZONS = (50, 100, 125, 150, 200)
PERIODS_S = (0.005, 0.01, 0.02)
PREVIEW_S = 1.5
QUICK_CONTROLLERS = ("C3", "C4")
QUICK_HORIZONS = (100, 150)
QUICK_PERIODS_S = (0.01, 0.02)


def build_parser():
    p = base_parser("ocp-preview study horizon", __doc__.splitlines()[0], "out/robustness_horizon")
    p.set_defaults(solver=None)
    p.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=None,
                   help=f"controllers (default {' '.join(CONTROLLERS)}; quick {' '.join(QUICK_CONTROLLERS)})")
    p.add_argument("--horizons", nargs="+", type=positive_int, default=None,
                   help=f"N at dt = 0.01 s (default {' '.join(map(str, HORIZONS))}; "
                        f"quick {' '.join(map(str, QUICK_HORIZONS))})")
    p.add_argument("--periods", nargs="*", type=positive_float, default=None,
                   help=f"dt (s) at N dt = {PREVIEW_S} s (default {' '.join(map(str, PERIODS_S))}; "
                        f"quick {' '.join(map(str, QUICK_PERIODS_S))}; no value: no period sweep)")
    add_constraints_option(p)
    return p


def _key(ctrl: str, n: int, dt: float, constraints: str = "off") -> str:
    return f"{ctrl}_N={n}_dt={dt:g}" + ("_constraints=on" if constraints == "on" else "")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    code_start = code_state()
    if args.solver is None:
        args.solver = "ipopt" if args.quick else "fast"
    base = scenario_for(args)
    ctrls = tuple(args.controllers or (QUICK_CONTROLLERS if args.quick else CONTROLLERS))
    horizons = tuple(args.horizons or (QUICK_HORIZONS if args.quick else HORIZONS))
    periods = tuple(args.periods if args.periods is not None else (QUICK_PERIODS_S if args.quick else PERIODS_S))
    switches = tuple(dict.fromkeys(args.constraints))  # in the given order, once each
    robot = robot_params(args.robot)
    grid = {(c, n, 0.01) for c in ctrls for n in horizons}
    grid |= {(c, int(round(PREVIEW_S / dt)), dt) for c in ctrls for dt in periods}
    grid_sorted = [(c, n, dt, on) for c, n, dt in sorted(grid, key=lambda g: (g[0], g[2], g[1])) for on in switches]
    cases = [Case("C1_reference", case_params("C1", base.to_dict(), robot, n_steps=150, solver=args.solver))]
    for ctrl, n, dt, on in grid_sorted:
        sc = base.with_changes(dt_s=dt)
        cases.append(Case(_key(ctrl, n, dt, on), case_params(ctrl, sc.to_dict(), robot, n_steps=n, solver=args.solver,
                                                             constraints=on == "on")))
    t0 = time.perf_counter()
    outcomes = sweep(cases, args, "horizon")
    wall = time.perf_counter() - t0
    ref_hand = metric(outcomes, "C1_reference", "hand_cumulated_m_s")
    ref_bal = metric(outcomes, "C1_reference", "balance_cumulated_m_s")
    rows = []
    for ctrl, n, dt, on in grid_sorted:
        k = _key(ctrl, n, dt, on)
        rows.append({"key": k, "controller": ctrl, "n_steps": n, "dt_s": dt, "preview_s": n * dt, "constraints": on,
                     "status": outcomes[k].status, "error": outcomes[k].error,
                     "hand_normalised": metric(outcomes, k, "hand_cumulated_m_s") / ref_hand,
                     "balance_normalised": metric(outcomes, k, "balance_cumulated_m_s") / ref_bal,
                     "max_zmp_error_m": metric(outcomes, k, "max_zmp_error_m"),
                     "min_support_margin_m": metric(outcomes, k, "min_support_margin_m"),
                     "steps_outside_support": _optional(outcomes, k, "steps_outside_support"),
                     "first_outside_support_t_s": _optional(outcomes, k, "first_outside_support_t_s"),
                     "solve_time_median_s": metric(outcomes, k, "solve_time_median_s"),
                     "fell": fell(outcomes, k), "fall_reason": _optional(outcomes, k, "fall_reason"),
                     "simulated_s": _optional(outcomes, k, "simulated_s"),
                     "solver_failures": metric(outcomes, k, "solver_failures"),
                     "infeasible_previews": metric(outcomes, k, "infeasible_previews"),
                     "fallbacks": metric(outcomes, k, "fallbacks")})
    out = Path(args.out)
    figs = [_figure(rows, ctrls, horizons, periods, out / "horizon.png")]
    print(f"\nhorizon and period, solver {args.solver}, plant {args.plant}, {len(cases)} cases, wall {wall:.1f} s")
    print(f"{'controller':<6} {'N':>5} {'dt':>6} {'cons':>4} {'hand':>9} {'balance':>9} {'max|p-pbar|':>12} "
          f"{'margin':>9} {'outside':>7} {'failed':>6} {'infeas':>6} {'fallbk':>6} {'fell':>5} {'solve':>8}")
    for r in rows:
        print(f"{r['controller']:<6} {r['n_steps']:5d} {r['dt_s']:6.3f} {r['constraints']:>4} "
              f"{r['hand_normalised']:9.3g} {r['balance_normalised']:9.3g} {r['max_zmp_error_m'] * 1e3:10.1f}mm "
              f"{r['min_support_margin_m'] * 1e3:7.1f}mm {_count(r['steps_outside_support']):>7} "
              f"{_count(r['solver_failures']):>6} {_count(r['infeasible_previews']):>6} {_count(r['fallbacks']):>6} "
              f"{'-' if r['fell'] is None else str(r['fell']):>5} {r['solve_time_median_s'] * 1e3:6.1f}ms")
    print("margin: smallest signed distance of the measured ZMP to the real support (< 0: outside); outside: "
          "samples outside; failed / infeas / fallbk: previews that failed, were infeasible, fallbacks applied")
    write_json_atomic(out / "results.json", {"robot": args.robot,
        "plant": args.plant, "study": "horizon", "quick": args.quick, "solver": args.solver,
        "constraints": list(switches),
        "reference": {"hand_cumulated_m_s": ref_hand, "balance_cumulated_m_s": ref_bal, "n_steps": 150, "dt_s": 0.01},
        "rows": [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in r.items()}
                 for r in rows],
        "figures": [str(f) for f in figs], "wall_time_s": wall,
        "code": {"start": code_start, "end": code_state()},
        "cases_wall_time_s": sum(o.wall_time_s for o in outcomes.values()),
        "failed_cases": [k for k, o in outcomes.items() if not o.ok],
    })
    print(f"wrote {out / 'results.json'} and " + ", ".join(f.name for f in figs))
    return 0 if all(o.ok for o in outcomes.values()) else 1


def _optional(outcomes, key: str, name: str):  # noqa: ANN001, ANN202 (a metric that may be None or absent)
    o = outcomes.get(key)
    return None if o is None or not o.ok or o.result is None else o.result.get(name)


def _count(x: float | int | None) -> str:
    return "-" if x is None or x != x else str(int(x))


def _figure(rows: list[dict], ctrls: tuple, horizons: tuple, periods: tuple, path: Path) -> Path:
    """Balance (log scale: a diverging loop reaches 1e9) and hand errors against N and dt."""
    from ocp_preview.plots import _style, plt, save_figure

    fig, ax = plt.subplots(2, 2, figsize=(11, 7), sharex="col")
    for col, (axis, fixed, values, label) in enumerate((
            ("n_steps", ("dt_s", 0.01), horizons, "preview steps N (dt = 0.01 s)"),
            ("dt_s", ("preview_s", PREVIEW_S), periods, f"dt (s), at N dt = {PREVIEW_S} s"))):
        for ctrl in ctrls:
            for on in dict.fromkeys(r["constraints"] for r in rows):
                sel = [r for r in rows if r["controller"] == ctrl and r["constraints"] == on
                       and abs(r[fixed[0]] - fixed[1]) < 1e-9]
                by = {r[axis]: r for r in sel}
                x = np.asarray([v for v in values if v in by], dtype=float)
                style = {**_style(ctrl), "marker": "o" if on == "off" else "s", "markevery": 1}
                if on == "on":
                    style["linestyle"] = "--"
                label = ctrl if on == "off" else f"{ctrl}, constraints"
                ax[0, col].semilogy(x, [by[v]["balance_normalised"] for v in x], label=label, **style)
                ax[1, col].semilogy(x, [by[v]["hand_normalised"] for v in x], label=label, **style)
        ax[0, col].axhline(1.0, color="0.5", lw=0.8, ls=":")
        ax[1, col].axhline(1.0, color="0.5", lw=0.8, ls=":")
        ax[0, col].set(ylabel="ZMP error (C1 at N = 150 = 1)", title="balance")
        ax[1, col].set(xlabel=label, ylabel="hand error (C1 = 1)", title="hand")
        for a in ax[:, col]:
            a.grid(alpha=0.3, which="both")
    ax[0, 0].legend()
    return save_figure(fig, path)


if __name__ == "__main__":
    raise SystemExit(main())
