"""``cbpa nod``: the opinion-dynamics lab (critical attention, bifurcation, simulation).

    cbpa nod critical    --graph ring:8 --gamma 1 --d 1 [--json]
    cbpa nod bifurcation --graph ring:8 --u-range 0:3:61 --out fig.png [--json]
    cbpa nod simulate    --graph ring:8 --input 0:0:0.2 --t-end 60 --out fig.png [--json]

Graph specs: ring:N, path:N, complete:N, star:N, random:N:P[:SEED], geometric:N:DEG[:SEED]
or a CSV adjacency file. Rates (d, u, α…δ, inputs) are in 1/s, times in s.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np
import scipy.sparse as sp

from console.cli import CLIError


def _finite(name: str, value: float | None) -> float | None:
    if value is not None and not math.isfinite(value):
        raise CLIError(f"--{name} must be a finite number, got {value}")
    return value


def _add_model_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--graph", required=True,
                   help="ring:N, path:N, complete:N, star:N, random:N:P[:SEED], "
                        "geometric:N:DEG[:SEED] or FILE.csv")
    p.add_argument("--alpha", type=float, default=0.0, help="self same-option coupling α ≥ 0")
    p.add_argument("--beta", type=float, default=0.0, help="self cross-option coupling β")
    p.add_argument("--gamma", type=float, default=1.0, help="neighbour same-option coupling γ")
    p.add_argument("--delta", type=float, default=0.0, help="neighbour cross-option coupling δ")
    p.add_argument("--d", default="1.0",
                   help="resistance d > 0 (1/s): one value, or one per agent comma-separated")
    p.add_argument("--options", type=int, default=2, help="number of options N_o ≥ 2")
    p.add_argument("--seed", type=int, default=0, help="seed for random graphs and noise")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")


def _graph(args: argparse.Namespace) -> sp.csr_matrix:
    from console.agents.graphs import parse_graph_spec

    return parse_graph_spec(args.graph, rng=np.random.default_rng(args.seed))


def _params(args: argparse.Namespace, n_agents: int, **extra: Any) -> Any:
    from console.agents.nod import NODParams

    for name in ("alpha", "beta", "gamma", "delta"):
        _finite(name, getattr(args, name))
    if args.options < 2:
        raise CLIError(f"--options must be ≥ 2, got {args.options}")
    try:
        d_vals = [float(x) for x in str(args.d).split(",")]
    except ValueError:
        raise CLIError(f"--d must be a number or comma-separated numbers, got {args.d!r}"
                       ) from None
    if not all(math.isfinite(x) and x > 0 for x in d_vals):
        raise CLIError(f"--d (resistance) must be finite and > 0, got {args.d}")
    if len(d_vals) == 1:
        d: float | np.ndarray = d_vals[0]
    elif len(d_vals) == n_agents:
        d = np.asarray(d_vals)
    else:
        raise CLIError(f"--d has {len(d_vals)} values; the graph has {n_agents} agents")
    return NODParams(d=d, alpha=args.alpha, beta=args.beta, gamma=args.gamma,
                     delta=args.delta, **extra)


def _emit_json(data: dict[str, Any]) -> None:
    json.dump(data, sys.stdout, indent=None)
    sys.stdout.write("\n")


def _save(fig: Any, out: str) -> None:
    """Lay out ``fig``, write it to ``out`` and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    try:
        fig.savefig(out, dpi=110)
    except OSError as exc:
        raise CLIError(f"cannot write figure {out!r}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# -- critical ----------------------------------------------------------------------------


def _cmd_critical(args: argparse.Namespace) -> int:
    from console.agents.analysis import critical_attention

    A = _graph(args)
    crit = critical_attention(A, _params(args, A.shape[0]))
    if args.json:
        _emit_json({"n_agents": A.shape[0], "n_options": args.options, **crit.to_dict()})
        return 0
    vec = np.array2string(crit.eigenvector, precision=4, max_line_width=100, threshold=40)
    print(f"graph        {args.graph} ({A.shape[0]} agents, {A.nnz // 2} edges)")
    print(f"mode         {crit.mode}")
    print(f"u*           {crit.u_star:.6g} 1/s")
    print(f"eigenvalue   {crit.eigenvalue:.6g} (λ_max {crit.lambda_max:.6g}, "
          f"λ_min {crit.lambda_min:.6g})")
    print(f"eigenvector  {vec}")
    return 0


# -- bifurcation -------------------------------------------------------------------------


def _u_range(text: str) -> np.ndarray:
    parts = text.split(":")
    try:
        lo, hi, k = float(parts[0]), float(parts[1]), int(parts[2])
        if len(parts) != 3:
            raise ValueError
    except (ValueError, IndexError):
        raise CLIError(f"--u-range must be LO:HI:COUNT, got {text!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or hi <= lo or k < 2:
        raise CLIError(f"--u-range needs 0 ≤ LO < HI and COUNT ≥ 2, got {text!r}")
    if k > 2000:
        raise CLIError(f"--u-range COUNT must be ≤ 2000, got {k}")
    return np.linspace(lo, hi, k)


def _segments(u: np.ndarray, y: np.ndarray, stable: np.ndarray
              ) -> list[tuple[np.ndarray, np.ndarray, bool]]:
    """Split a branch into runs of equal stability (adjacent runs share an end point)."""
    out = []
    start = 0
    for k in range(1, len(u) + 1):
        if k == len(u) or stable[k] != stable[start]:
            end = min(k + 1, len(u))
            out.append((u[start:end], y[start:end], bool(stable[start])))
            start = k
    return out


def _cmd_bifurcation(args: argparse.Namespace) -> int:
    from console.agents.analysis import bifurcation_diagram

    u_values = _u_range(args.u_range)
    A = _graph(args)
    params = _params(args, A.shape[0])
    if A.shape[0] * args.options > 600:
        raise CLIError("bifurcation diagrams are for small graphs (N·N_o ≤ 600)")
    diag = bifurcation_diagram(A, params, args.options, u_values,
                               rng=np.random.default_rng(args.seed))
    if args.out:
        plt = _pyplot()
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        colors = {"neutral": "0.3", "+": "tab:blue", "−": "tab:red"}
        for br in diag.branches:
            u_b, y_b, st_b = br.u, br.amplitude, br.stable
            if br.label != "neutral" and u_b.size and st_b[0]:
                # Draw the branch from the pitchfork point, not from the first grid value.
                u_b = np.concatenate([[diag.critical.u_star], u_b])
                y_b = np.concatenate([[0.0], y_b])
                st_b = np.concatenate([[True], st_b])
            for uu, yy, st in _segments(u_b, y_b, st_b):
                ax.plot(uu, yy, "-" if st else "--", color=colors.get(br.label, "k"), lw=1.8)
        ax.axvline(diag.critical.u_star, color="k", lw=0.8, ls=":")
        ax.annotate(f"u* = {diag.critical.u_star:.3g}", (diag.critical.u_star, 0),
                    textcoords="offset points", xytext=(4, 6), fontsize=9)
        ax.plot([], [], "k-", label="stable")
        ax.plot([], [], "k--", label="unstable")
        ax.legend(loc="upper left", fontsize=9)
        ax.set_xlabel("attention u (1/s)")
        ax.set_ylabel("⟨z, φ⟩ along the critical mode")
        ax.set_title(f"{args.graph}: {diag.critical.mode}, N_o = {args.options}")
        _save(fig, args.out)
    if args.json:
        _emit_json(diag.to_dict())
    elif not args.out:
        print(f"u* = {diag.critical.u_star:.6g} 1/s ({diag.critical.mode}); "
              "pass --out FILE.png or --json for the diagram")
    else:
        print(f"u* = {diag.critical.u_star:.6g} 1/s ({diag.critical.mode}); wrote {args.out}")
    return 0


# -- simulate ----------------------------------------------------------------------------


def _inputs(specs: list[str], n: int, no: int) -> np.ndarray:
    b = np.zeros((n, no))
    for s in specs:
        parts = s.split(":")
        try:
            if len(parts) != 3:
                raise ValueError
            i, j, v = int(parts[0]), int(parts[1]), float(parts[2])
        except ValueError:
            raise CLIError(f"--input must be AGENT:OPTION:VALUE, got {s!r}") from None
        if not 0 <= i < n:
            raise CLIError(f"--input {s!r}: agent index {i} out of range 0..{n - 1}")
        if not 0 <= j < no:
            raise CLIError(f"--input {s!r}: option index {j} out of range 0..{no - 1}")
        if not math.isfinite(v):
            raise CLIError(f"--input {s!r}: value must be finite")
        b[i, j] += v
    return b


def _cmd_simulate(args: argparse.Namespace) -> int:
    from console.agents.nod import OpinionNetwork

    for name in ("t_end", "dt", "u", "tau_u", "u_min", "u_max", "u_th", "n_hill", "noise"):
        _finite(name.replace("_", "-"), getattr(args, name))
    if args.t_end <= 0 or args.dt <= 0 or args.dt > args.t_end:
        raise CLIError("--t-end and --dt must be > 0 with --dt ≤ --t-end")
    if args.t_end / args.dt > 2_000_000:
        raise CLIError("too many steps: raise --dt or lower --t-end")
    if args.noise < 0:
        raise CLIError(f"--noise must be ≥ 0, got {args.noise}")
    A = _graph(args)
    n = A.shape[0]
    attention = {k: getattr(args, k) for k in ("tau_u", "u_min", "u_max", "u_th", "n_hill")
                 if getattr(args, k) is not None}
    if args.u is not None:
        u0 = args.u
    elif attention:
        u0 = attention.get("u_min", 0.5)
    else:
        u0 = 1.0
    params = _params(args, n, u=u0, **attention)
    net = OpinionNetwork(A, params, n_options=args.options)
    b = _inputs(args.input or [], n, args.options)
    rng = np.random.default_rng(args.seed)
    Z0 = args.noise * rng.standard_normal((n, args.options))
    n_steps = max(1, round(args.t_end / args.dt))
    traj = net.simulate(Z0, None, b, args.t_end, dt=args.dt, method=args.method,
                        record_every=max(1, n_steps // 400))
    from console.agents.nod import strongest_option

    dec = strongest_option(traj.Z[-1], threshold=args.undecided)
    if args.out:
        plt = _pyplot()
        fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
        cmap = plt.get_cmap("tab10")
        for j in range(args.options):
            for i in range(n):
                ax1.plot(traj.t, traj.Z[:, i, j], color=cmap(j % 10), lw=1,
                         label=f"option {j}" if i == 0 else None)
        ax1.set_ylabel("opinion z_ij")
        ax1.legend(loc="upper left", fontsize=8)
        ax2.plot(traj.t, traj.u, lw=1)
        ax2.set_ylabel("attention u_i (1/s)")
        ax2.set_xlabel("time (s)")
        ax1.set_title(f"{args.graph}: {n} agents, {args.options} options")
        _save(fig, args.out)
    if args.json:
        _emit_json({
            "t": traj.t.tolist(),
            "z": traj.Z.tolist(),
            "u": traj.u.tolist(),
            "option": dec.option.tolist(),
            "undecided": dec.undecided.tolist(),
        })
    else:
        counts = np.bincount(dec.option, minlength=args.options)
        print(f"t = {traj.t[-1]:g} s: agents per option {counts.tolist()}, "
              f"undecided {int(dec.undecided.sum())}, mean attention {traj.u[-1].mean():.4g}"
              + (f"; wrote {args.out}" if args.out else ""))
    return 0


# -- registration ------------------------------------------------------------------------


def _nod_help(args: argparse.Namespace) -> int:
    args._parser.print_help()
    return 0


def register(p: argparse.ArgumentParser) -> None:
    """The ``cbpa nod`` sub-subcommands."""
    p.set_defaults(func=_nod_help, _parser=p)
    sub = p.add_subparsers(dest="nod_command", metavar="SUBCOMMAND")

    c = sub.add_parser("critical", help="critical attention u*, mode and critical eigenvector")
    _add_model_args(c)
    c.set_defaults(func=_cmd_critical)

    b = sub.add_parser("bifurcation", help="equilibria against attention u (pitchfork)")
    _add_model_args(b)
    b.add_argument("--u-range", default="0:3:61", help="LO:HI:COUNT attentions (1/s)")
    b.add_argument("--out", help="write the diagram to this image file")
    b.set_defaults(func=_cmd_bifurcation)

    s = sub.add_parser("simulate", help="simulate opinions and attention; plot z(t), u(t)")
    _add_model_args(s)
    s.add_argument("--input", action="append", metavar="AGENT:OPTION:VALUE",
                   help="constant input b_ij (1/s); repeatable")
    s.add_argument("--t-end", type=float, default=60.0, help="duration (s)")
    s.add_argument("--dt", type=float, default=0.05, help="step (s)")
    s.add_argument("--method", choices=("euler", "rk4"), default="rk4")
    s.add_argument("--u", type=float, help="static attention, or initial attention (1/s)")
    s.add_argument("--tau-u", type=float, help="attention time constant (s): dynamic attention")
    s.add_argument("--u-min", type=float, help="attention floor S_u(0) (1/s)")
    s.add_argument("--u-max", type=float, help="attention ceiling S_u(∞) (1/s)")
    s.add_argument("--u-th", type=float, help="Hill half-activation level")
    s.add_argument("--n-hill", type=float, help="Hill exponent")
    s.add_argument("--noise", type=float, default=0.0,
                   help="std of random initial opinions (seeded by --seed)")
    s.add_argument("--undecided", type=float, default=0.0,
                   help="an agent whose max opinion is ≤ this is undecided")
    s.add_argument("--out", help="write the two-panel figure to this image file")
    s.set_defaults(func=_cmd_simulate)
