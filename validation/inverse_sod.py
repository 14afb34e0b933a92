"""Inverse problem: recover the Sod left-state pressure from a density profile by gradient descent.

A twin experiment with the differentiable oracle (`jaxsph.gradients`). The
target is the density profile of a sod_1d-like tube (`jaxsph.cases` ``sod_1d``
at ``--n`` particles per unit length on the left, n/8 on the right) with the
true left pressure ``P_L = 1`` after ``--steps`` steps at a fixed dt. Starting
from ``P_L = 0.8`` (20 % off), gradient descent on ``log P_L`` minimises

    loss(P_L) = mean_k (rho(x_k; P_L) - rho_target(x_k))^2 / mean_k rho_target(x_k)^2

where ``rho(x_k)`` is the SPH density interpolated on a fixed grid of ``--bins``
points ``x_k`` in [0.5, 1.5] (the neighbourhood of the interface):
``rho(x_k) = sum_j m_j W(|x_k - x_j|, h_j)``. Each iteration is one jitted
reverse-mode gradient through the whole run (`gradients.value_and_grad`, 100+
checkpointed steps); the step length comes from Barzilai-Borwein (a secant in
one dimension) with Armijo backtracking, the first step moving ``log P_L`` by at
most 0.05. It stops when the relative change of ``P_L`` falls below ``--tol``.

Writes ``DIR/inverse_sod.json`` (settings, history, result, timings, machine)
and ``DIR/inverse_sod.png`` (loss and P_L against iteration, final profile).
Exit code 0 if the recovered ``P_L`` is within 1 % of the truth, else 1.

Usage::

    python validation/inverse_sod.py --out out/inverse
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

P_TRUE = 1.0
#: Convergence criterion of the issue: within 1 % of the truth.
TARGET_ACCURACY = 0.01


def _machine() -> dict:
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f
                          if line.startswith("model name")), "")
    except OSError:
        pass
    return dict(node=platform.node(), cpu=model or platform.processor(), nproc=os.cpu_count(),
                python=platform.python_version())


def build_problem(n: int, steps: int, bins: int, start: float):
    """Set up the twin experiment: returns (value_and_grad, target, plan, build, x_bins)."""
    import jax
    import jax.numpy as jnp

    from jaxsph import gradients
    from jaxsph.oracle import kernels

    build = gradients.case_builder("sod_1d", n=n, h_tolerance=1e-13)
    state, params = build(P_L=start)
    # Fixed dt and capacities from the starting guess (what an inverse problem
    # knows); the run at the truth is checked against them below.
    plan = gradients.plan(state, params, steps, safety=0.4, max_levels=1)
    x_bins = jnp.linspace(0.5, 1.5, bins)
    gk = kernels.kernel_gamma(1, params.kernel)

    def profile(final):
        dx = x_bins[:, None] - final.x[None, :, 0]
        w = kernels.w(jnp.abs(dx), final.h[None, :], 1, params.kernel)
        inside = jnp.abs(dx) < gk * final.h[None, :]
        return jnp.sum(jnp.where(inside, final.m[None, :] * w, 0.0), axis=1)

    def loss(log_p, target):
        st, pa = build(P_L=jnp.exp(log_p))
        final, diag = gradients.simulate(st, pa, steps, plan.dt, plan.grid)
        prof = profile(final)
        value = jnp.mean((prof - target) ** 2) / jnp.mean(target**2)
        return value, (diag, prof, final.dt)

    vg = jax.jit(jax.value_and_grad(loss, has_aux=True))

    def value_and_grad(log_p, target):
        (value, (diag, prof, cfl_dt)), g = vg(jnp.asarray(log_p, jnp.float64), target)
        gradients.check(diag)
        if plan.dt > float(cfl_dt):
            raise RuntimeError(f"fixed dt {plan.dt} exceeds the CFL step {float(cfl_dt)} "
                               f"at P_L = {math.exp(log_p)}")
        return float(value), float(g), np.asarray(prof)

    ones = jnp.ones(bins)
    _, _, target = value_and_grad(math.log(P_TRUE), ones)
    return value_and_grad, jnp.asarray(target), plan, build, np.asarray(x_bins)


def descend(value_and_grad, target, start: float, max_iter: int, tol: float,
            first_step: float = 0.05):
    """Gradient descent on log P_L (Barzilai-Borwein step, Armijo backtracking)."""
    theta = math.log(start)
    f, g, _ = value_and_grad(theta, target)
    history = [dict(iteration=0, P_L=start, loss=f, grad_log_p=g, evaluations=1)]
    step = first_step / max(abs(g), 1e-300)
    evals = 1
    for it in range(1, max_iter + 1):
        for _ in range(30):                     # Armijo backtracking on the BB step
            trial = theta - step * g
            f_new, g_new, _ = value_and_grad(trial, target)
            evals += 1
            if f_new <= f - 1e-4 * step * g * g or f_new <= 1e-30:
                break
            step *= 0.5
        s, y = trial - theta, g_new - g
        theta, f, g = trial, f_new, g_new
        history.append(dict(iteration=it, P_L=math.exp(theta), loss=f, grad_log_p=g,
                            evaluations=evals))
        if abs(s) < tol or f <= 1e-30:
            break
        step = abs(s * s / (s * y)) if s * y != 0 else step   # BB1: s.s / s.y
    return history


def plot(history, x_bins, target, start_profile, final_profile, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    it = [h["iteration"] for h in history]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    ax[0].semilogy(it, [max(h["loss"], 1e-300) for h in history], "o-")
    ax[0].set_xlabel("iteration")
    ax[0].set_ylabel("loss (relative mean-square density misfit)")
    ax[0].set_title("loss")
    ax[1].semilogy(it, [abs(h["P_L"] - P_TRUE) / P_TRUE for h in history], "o-")
    ax[1].axhline(TARGET_ACCURACY, color="k", ls=":", label="1 %")
    ax[1].set_xlabel("iteration")
    ax[1].set_ylabel("|P_L - P_true| / P_true")
    ax[1].set_title("left pressure")
    ax[1].legend()
    ax[2].plot(x_bins, target, "k-", lw=2, label="target (P_L = 1)")
    ax[2].plot(x_bins, start_profile, "C1--", label=f"start (P_L = {history[0]['P_L']:.3g})")
    ax[2].plot(x_bins, final_profile, "C0:", lw=2,
               label=f"recovered (P_L = {history[-1]['P_L']:.6g})")
    ax[2].set_xlabel("x")
    ax[2].set_ylabel("density")
    ax[2].set_title("profile at the final time")
    ax[2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--n", type=int, default=200,
                    help="particles per unit length on the left (sod_1d's n; CI size is 400)")
    ap.add_argument("--steps", type=int, default=150, help="steps of every forward run")
    ap.add_argument("--bins", type=int, default=200, help="points of the density profile")
    ap.add_argument("--start", type=float, default=0.8, help="initial guess of P_L")
    ap.add_argument("--max-iter", type=int, default=40)
    ap.add_argument("--tol", type=float, default=1e-6,
                    help="stop when log P_L changes by less than this")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    import jaxsph  # noqa: F401  (64-bit JAX)

    t0 = time.perf_counter()
    value_and_grad, target, plan, build, x_bins = build_problem(args.n, args.steps, args.bins,
                                                                args.start)
    t_setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    history = descend(value_and_grad, target, args.start, args.max_iter, args.tol)
    t_descent = time.perf_counter() - t0
    p_final = history[-1]["P_L"]
    error = abs(p_final - P_TRUE) / P_TRUE
    converged = error <= TARGET_ACCURACY
    start_profile = value_and_grad(math.log(args.start), target)[2]
    final_profile = value_and_grad(math.log(p_final), target)[2]
    plot(history, x_bins, np.asarray(target), start_profile, final_profile,
         out / "inverse_sod.png")
    info = build.info
    report = dict(
        problem="recover the sod_1d left pressure from the density profile (twin experiment)",
        command="python validation/inverse_sod.py " + " ".join(sys.argv[1:] if argv is None
                                                                else argv),
        date=datetime.datetime.now().isoformat(timespec="seconds"),
        machine=_machine(),
        settings=dict(n=args.n, n_particles=info.n_particles, steps=args.steps, dt=plan.dt,
                      t_final=plan.dt * args.steps, bins=args.bins, P_true=P_TRUE,
                      start=args.start, tol=args.tol, max_iter=args.max_iter,
                      optimiser="gradient descent on log P_L, Barzilai-Borwein step, "
                                "Armijo backtracking"),
        result=dict(P_L=p_final, relative_error=error, converged_within_1_percent=converged,
                    iterations=history[-1]["iteration"],
                    gradient_evaluations=history[-1]["evaluations"]),
        timings=dict(setup_and_compile_s=t_setup, descent_s=t_descent,
                     s_per_gradient=t_descent / max(history[-1]["evaluations"] - 1, 1)),
        history=history,
    )
    (out / "inverse_sod.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"P_L: start {args.start}, recovered {p_final:.8f} (truth {P_TRUE}; relative error "
          f"{error:.2e}) after {history[-1]['iteration']} iterations "
          f"({history[-1]['evaluations']} gradients through {args.steps} steps of "
          f"{info.n_particles} particles); setup {t_setup:.1f} s, descent {t_descent:.1f} s")
    print(f"wrote {out / 'inverse_sod.png'} and {out / 'inverse_sod.json'}")
    return 0 if converged else 1


if __name__ == "__main__":
    sys.exit(main())
