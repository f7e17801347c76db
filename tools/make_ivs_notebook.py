"""Writes notebooks/ivs_joint.ipynb (no outputs). Rerun after editing the cells here."""

import nbformat as nbf

cells = []
md = lambda s: cells.append(nbf.v4.new_markdown_cell(s))
code = lambda s: cells.append(nbf.v4.new_code_cell(s))

md("""# The e-state space of one joint: VS, IVS and viable states

Rubrecht, Padois et al. (2012) show that keeping every constraint satisfied one step ahead is not enough:
with bounded deceleration some instant-safe states are **inevitable violation states** (IVS, Sect. 2.3).
This notebook maps them for one joint with the limits of Experiment 1 (Sect. 5.2):
±1 rad, ±1.5 rad/s, ±2 rad/s².

* `VS` — violating a position or velocity limit now, (10)-(13);
* `IVS` — instant-safe, but even the maximum deceleration (32) leaves the position limits;
* `viable` — the maximum-deceleration stop stays inside.""")
code("""import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
import matplotlib.pyplot as plt
import jaxsafe
from jaxsafe.plotting import plot_sweep, region_counts_text

limits = jaxsafe.JointLimits.create(q_min=-1.0, q_max=1.0, v_max=1.5, a_max=2.0, names=["joint"])
dt = 0.002
result = jaxsafe.sweep_joint(limits, dt, 301, 301)
bounds = jaxsafe.ivs_boundaries(limits, dt, np.linspace(result.v[0], result.v[-1], 601))
ax = plot_sweep(result, bounds, title=f"Experiment 1 limits, dt = {dt*1e3:g} ms\\n{region_counts_text(result)}")""")
md("""## How the regions move with the control period and the deceleration

The discrete boundary (solid) sits `|q̇| dt / 2` inside the continuous one (dashed): the discrete stop travels
`dt (m|q̇| − a dt m(m+1)/2)`, `m = ⌊|q̇|/(a dt)⌋`. The IVS area grows as `v²/(2a)` when the deceleration drops.""")
code("""fig, axes = plt.subplots(2, 3, figsize=(15, 9), constrained_layout=True)
for ax, dt_i in zip(axes[0], (0.002, 0.05, 0.2)):
    r = jaxsafe.sweep_joint(limits, dt_i, 201, 201)
    b = jaxsafe.ivs_boundaries(limits, dt_i, np.linspace(r.v[0], r.v[-1], 401))
    plot_sweep(r, b, ax=ax, title=f"dt = {dt_i*1e3:g} ms, a = 2 rad/s²\\nIVS: {r.counts()['IVS']} cells")
for ax, a in zip(axes[1], (4.0, 2.0, 1.0)):
    l = limits.replace(a_max=jnp.array([a]), a_min=jnp.array([-a]))
    r = jaxsafe.sweep_joint(l, 0.002, 201, 201)
    b = jaxsafe.ivs_boundaries(l, 0.002, np.linspace(r.v[0], r.v[-1], 401))
    plot_sweep(r, b, ax=ax, title=f"dt = 2 ms, a = {a:g} rad/s²\\nIVS: {r.counts()['IVS']} cells")""")
md("""## The envelope

The controller treats the limits shrunk by `e_j` (Sect. 5.1.2; Experiment 1 uses `e_j = 0.1` rad).
Mapping the controller's view shows what the envelope buys: every state it calls viable stops
0.1 rad inside the physical limit.""")
code("""shrunk_lo, shrunk_hi = limits.controller_position_limits()
with_env = limits.replace(envelope=jnp.array([0.1]))
lo, hi = with_env.controller_position_limits()
controller_view = limits.replace(q_min=lo, q_max=hi)
r_env = jaxsafe.sweep_joint(controller_view, dt, result.q, result.v)
print("viable cells, physical limits:", result.counts()["viable"], " controller view (e_j = 0.1 rad):", r_env.counts()["viable"])
ax = plot_sweep(r_env, jaxsafe.ivs_boundaries(controller_view, dt, np.linspace(result.v[0], result.v[-1], 601)),
                title="controller view with envelope e_j = 0.1 rad (regions relative to q ∈ [−0.9, 0.9])")
ax.axvline(-1.0, color="k", lw=0.8, ls=":"); ax.axvline(1.0, color="k", lw=0.8, ls=":")""")
md("""## Naive F_P vs compatible F_P' in closed loop

An adversarial operator asks for full speed toward the upper limit; the joint executes the command exactly.
With the naive position constraint (18)-(19) the box becomes empty near the limit (the condition (25)), the
acceleration limit wins and the joint overshoots by about `v_max²/(2a)` = 0.5625 rad ("could reach 0.56 rad").
With F_P' (26)-(29) the intersection is never empty and the joint stops at `q_M − a dt²/8` (30).""")
code("""op = jaxsafe.push_toward_limit(limits, upper=True)
runs = {pos: jaxsafe.joint_closed_loop(limits, jnp.array([-0.9]), jnp.zeros(1), dt, 1500, op, position=pos)
        for pos in ("naive", "compatible")}
ax = plot_sweep(result, bounds, title="closed loop over the e-state map (exact execution, dt = 2 ms)")
handles = list(ax.get_legend().legend_handles)
for (pos, tr), style in zip(runs.items(), ("m-", "b-")):
    line, = ax.plot(tr.q[:, 0], tr.qdot[:, 0], style, lw=2.2, label=f"{pos} closed loop: max q = "
                    f"{float(tr.q.max()):.4f} rad, {int(tr.infeasible.sum())} infeasible steps")
    handles.append(line)
ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize=8, frameon=False)
for pos, tr in runs.items():
    print(f"{pos:10s} max q = {float(tr.q.max()):.6f} rad, overshoot = {float(tr.q.max()) - 1:.4f} rad, "
          f"infeasible steps = {int(tr.infeasible.sum())}")""")
code("""t = np.arange(runs["naive"].q.shape[0]) * dt
fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 3.8), constrained_layout=True)
for pos, tr in runs.items():
    a1.plot(t, tr.q[:, 0], label=pos)
    a2.plot(t, tr.qdot[:, 0], label=pos)
a1.axhline(1.0, color="k", ls=":", label="q_max")
a1.set(xlabel="time [s]", ylabel="q [rad]", title="position"); a1.legend()
a2.set(xlabel="time [s]", ylabel="q̇ [rad/s]", title="velocity (executed command)"); a2.legend()""")

nb = nbf.v4.new_notebook(cells=cells, metadata={
    "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}})
nbf.write(nb, "notebooks/ivs_joint.ipynb")
print("wrote notebooks/ivs_joint.ipynb")
