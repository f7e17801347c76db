"""Writes notebooks/paper_experiments.ipynb (no outputs). Rerun after editing the cells here."""

import nbformat as nbf

cells = []
md = lambda s: cells.append(nbf.v4.new_markdown_cell(s))
code = lambda s: cells.append(nbf.v4.new_code_cell(s))

md("""# The three experiments of Rubrecht et al. (2012), Sect. 5, in closed loop

Exact execution (Sect. 2: `q(k+1) = q(k) + dt qdot(k+1)`), the paper's limits and envelopes, short
durations so that the notebook runs on a CPU (the CLI `jaxsafe simulate --experiment 1|2|3 --out DIR`
runs them at full length). Each run gives the counterparts of Figs. 10, 11 and 13 and the numbers of
`results.json`; the table at the end puts them next to the paper's.

1. fold-up to the joint limits: ±1.0 rad, ±1.5 rad/s, ±2.0 rad/s², 3 joints, naive F_P vs compatible F_P';
2. cutter-head clutter with Algorithm 1: a = 1.0 rad/s², ASB deceleration 0.9, e_j = 0.1 rad, e_c = 0.1 m;
3. plane with Algorithm 2 and SAT: d_i = 0.15 m, d_s = 0.07 m, e_c = 0.05 m, chatter against Algorithm 1.""")
code("""import jax
jax.config.update("jax_enable_x64", True)
import matplotlib.pyplot as plt
from jaxsafe.paper.experiments import experiment, run_experiment, trace_metrics
from jaxsafe.plotting.controller import plot_run

rows = {}
def run(number, mode, duration, smooth_policy="relax"):
    exp = experiment(number, mode, duration=duration, smooth_policy=smooth_policy)
    trace = run_experiment(exp)
    metrics = trace_metrics(exp, trace)
    distance, self_distance = metrics.pop("_distance"), metrics.pop("_self_distance")
    label = mode if mode != "alg2" or number != 3 else f"alg2 {smooth_policy}"
    plot_run(exp, trace, distance, title=f"experiment {number}, {label}, {duration:g} s",
             self_distance=self_distance)
    rows[(number, label)] = metrics
    return metrics""")
md("""## Experiment 1: naive F_P (18)-(19) against compatible F_P' (26)-(29)

The paper: the naive constraints could overshoot the position limit by up to `1.5² / (2·2) = 0.56` rad
(the stop from the velocity limit); the compatible ones never do in exact execution (the real robot
showed 0.03 rad, an execution error).""")
code("""for mode in ("naive", "compatible"):
    m = run(1, mode, 3.0)
    print(mode, "overshoot past the controller limit:", round(m["max_joint_limit_overshoot_rad"], 4), "rad")""")
md("""## Experiment 2: cutter head, Algorithm 1

The approaches end inside e_c's neighbourhood without collision; the ASB takes over at the arrivals,
which makes the accelerations chatter.""")
code("""m = run(2, "alg1", 4.0)
print("min distance", round(m["min_distance_m"], 4), "m; collisions", m["collisions"],
      "; ASB take-overs", m["asb_takeovers"])""")
md("""## Experiment 3: plane, Algorithm 2 with SAT against Algorithm 1

Chatter: switches between the task's command and the stop per second, total variation of the
commanded acceleration per second [rad/s³], and ASB take-overs per second. Algorithm 2 runs twice:
with the SAT rows loosened when the maximum deceleration violates them (`relax`, jaxsafe's default
for this experiment) and dropped as Algorithm 2 prints it (`drop`). The arrival at 0.5 m/s is faster
than the SAT allows: dropping lets the task spend the ASB2 margin down to e_c, where the controller
then alternates between the task and the stop; loosening keeps the SAT shaping the arrival.""")
code("""for mode, policy in (("alg2", "relax"), ("alg2", "drop"), ("alg1", "relax")):
    m = run(3, mode, 3.0, policy)
    print(mode, policy, "min distance", round(m["min_distance_m"], 4), "m; chatter", m["chatter"])""")
md("""## Results against the paper""")
code("""keys = ("max_joint_limit_overshoot_rad", "min_distance_m", "collisions", "infeasible_steps", "asb_takeovers")
fmt = lambda v: f"{v:24.4g}" if v is not None else f"{'-':>24s}"
print(f"{'run':20s}" + "".join(f"{k[:22]:>24s}" for k in keys) + f"{'switches/s':>12s}{'TV/s':>10s}")
for (number, label), m in rows.items():
    c = m["chatter"]
    print(f"{f'exp {number} {label}':20s}" + "".join(fmt(m[k]) for k in keys)
          + f"{c['task_stop_switches_per_s']:12.4g}{c['acceleration_total_variation_per_s']:10.4g}")
print()
for number in (1, 2, 3):
    print(f"paper, experiment {number}:", rows[next(k for k in rows if k[0] == number)]["paper"])""")

nb = nbf.v4.new_notebook()
nb.cells = cells
nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
nbf.write(nb, "notebooks/paper_experiments.ipynb")
