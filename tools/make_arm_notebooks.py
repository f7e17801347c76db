"""Writes notebooks/ivs_arm.ipynb and notebooks/asb_stops.ipynb (no outputs).

Rerun after editing the cells here: ``python tools/make_arm_notebooks.py``.
Both notebooks use a small demo scene (the arm and one spherical rock) so that
each runs on CPU in well under a minute (tests/test_notebooks.py executes them):
every ASB compile grows with the pair types of the scene, the cutter-head scene
takes minutes. ``jaxsafe sweep --scene cutterhead ...`` maps the real one.
"""

import pathlib

import nbformat as nbf

NOTEBOOKS = pathlib.Path(__file__).resolve().parent.parent / "notebooks"

# One scene for both notebooks: the bundled arm6.xml and a rock in front of it.
# The pedestal pairs are excluded (only the rock is checked), so the ASB has two
# pair types to compile (capsule-sphere, sphere-sphere).
SCENE_CELL = '''import os
from jaxsafe.scene import Scene, models_dir

ROCK_XML = """
<mujoco model="arm6_rock">
  <include file="arm6.xml"/>
  <worldbody>
    <geom name="rock" class="env" type="sphere" size="0.25" pos="1.2 0 1.3" rgba="0.5 0.45 0.4 1"/>
  </worldbody>
  <contact>  <!-- demo: only the rock is an obstacle (a short compile) -->
    <exclude body1="base" body2="link3"/> <exclude body1="base" body2="link4"/>
    <exclude body1="base" body2="link5"/> <exclude body1="base" body2="link6"/>
  </contact>
</mujoco>"""
with open(os.path.join(models_dir(), "arm6.xml"), "rb") as f:
    scene = Scene.from_mjcf(ROCK_XML, assets={"arm6.xml": f.read()}, self_collision=False)
limits = scene.limits
print(scene, "| joints:", scene.joint_names)
print("pairs:", [scene.pair_names(p) for p in range(scene.num_pairs)])'''


def notebook(cells):
  nb = nbf.v4.new_notebook()
  nb.cells = [nbf.v4.new_markdown_cell(s) if kind == "md" else nbf.v4.new_code_cell(s)
              for kind, s in cells]
  nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                               "language": "python"}
  return nb


IVS_ARM = [
    ("md", """# IVS maps of the whole arm (Sect. 2.3, Fig. 3)

Where is the e-state space of the 6-DOF arm viable, inevitably violating, or violating now?
First the 1-joint map (exact closed form), then slices of the arm's e-state space in a scene,
labelled cell by cell by the certified ASB check of the maximum-deceleration stop (32)
(`jaxsafe.sweep.arm.sweep_arm`), and last what the naive position constraint F_P (18)-(19) does
there compared with the compatible F_P' (26)-(29).

**Inner approximation.** With obstacles, "not certified by the maximum-deceleration stop" is an
inner approximation of the IVS set, not the set itself: another control sequence (steering
instead of braking straight) might avoid the obstacle. Certified cells are viable for sure.
Without obstacles the arm's labels equal the 1-joint closed form (tested in
`tests/test_sweep_arm.py`).

Grids and the scene are small so that the notebook runs in seconds on CPU: the arm and one rock
(the pedestal pairs left out). `jaxsafe sweep --scene cutterhead --slice phase:j2_shoulder
--grid 256 256 --out DIR` maps the cutter-head scene (its ASB compiles for minutes on CPU)."""),
    ("code", """import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

from jaxsafe.constraints import is_incompatible, joint_command_bounds
from jaxsafe.controller.joint_loop import joint_closed_loop
from jaxsafe.limits import JointLimits
from jaxsafe.plotting import plot_sweep
from jaxsafe.plotting.arm import plot_arm_map
from jaxsafe.sweep import Region, ivs_boundaries, sweep_joint
from jaxsafe.sweep.arm import slice_axes, sweep_arm
from jaxsafe.sweep.arm.labels import CERTIFIED_LABELS, VIOLATING_LABELS, ArmRegion
from jaxsafe.sweep.arm.slices import joint_pair_slice, joint_phase_slice

DT = 0.002  # control period [s]"""),
    ("md", "## 1. One joint (Experiment 1): the closed form"),
    ("code", """one = JointLimits.create(-1.0, 1.0, v_max=1.5, a_max=2.0)
joint_map = sweep_joint(one, DT, 101, 101)
plot_sweep(joint_map, ivs_boundaries(one, DT, np.linspace(-1.65, 1.65, 201)),
           title="one joint, Experiment 1 limits (±1 rad, ±1.5 rad/s, ±2 rad/s²), dt = 2 ms")
joint_map.counts()"""),
    ("md", "## 2. The arm and a rock"),
    ("code", SCENE_CELL),
    ("md", """## 3. Joint limits only: the azimuth of the upright arm

With the other joints at 0 the arm stands upright on the azimuth axis: turning it moves no
geom, so only the azimuth's limits decide (±2.8 rad, ±1.5 rad/s, 1 rad/s², e_j = 0.1 rad).
The map equals the 1-joint closed form cell by cell, and its border follows the closed-form
discrete boundary (dashed) through the controller limits ±2.7 rad."""),
    ("code", """azimuth = joint_phase_slice(np.zeros(scene.n), 0, names=scene.joint_names)
free_map = sweep_arm(scene, azimuth, slice_axes(azimuth, limits, (24, 24)), dt=DT)
lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
az = JointLimits.create(lo[0], hi[0], float(limits.v_max[0]), float(limits.a_max[0]))
closed = sweep_joint(az, DT, *free_map.axes).label
arm_regions = np.select([np.isin(free_map.label, VIOLATING_LABELS),
                         np.isin(free_map.label, CERTIFIED_LABELS)], [Region.VS, Region.VIABLE], Region.IVS)
print("cells equal to the 1-joint closed form:", int((arm_regions == closed).sum()), "of", closed.size)
ax = plot_arm_map(free_map, title="joint limits only: " + free_map.slice.description)
b = ivs_boundaries(az, DT, np.linspace(free_map.axes[1][0], free_map.axes[1][-1], 301))
ax.plot(b.discrete_upper, b.v, "b--", lw=1.2)
ax.plot(b.discrete_lower, b.v, "b--", lw=1.2);"""),
    ("md", """## 4. With the rock: the shoulder tilting toward it

The shoulder (j2) tilts the arm toward +x, where the rock is. Fast toward it (q̇ > 0) the stop
reaches the rock (`stop_collides`: not certified, an inner approximation of the IVS set);
at the same speed away from it the stop is certified. The other joints are at 0."""),
    ("code", """shoulder = joint_phase_slice(np.zeros(scene.n), 1, names=scene.joint_names)
rock_map = sweep_arm(scene, shoulder, slice_axes(shoulder, limits, (24, 24)), dt=DT)
plot_arm_map(rock_map, title="with the rock: " + rock_map.slice.description)
{k: v for k, v in rock_map.counts().items() if v}"""),
    ("md", """The same scene in the (q_2, q_3) plane (shoulder, elbow) at a fixed joint velocity moving
toward the rock: where the arm starts decides whether its stop is certified. One kernel serves every
slice of the scene (the slice is data), so these maps do not compile again."""),
    ("code", """qdot = np.array([0.0, 0.8, 0.8, 0.0, 0.0, 0.0])
pair = joint_pair_slice(np.zeros(scene.n), 1, 2, qdot=qdot, names=scene.joint_names)
pair_map = sweep_arm(scene, pair, slice_axes(pair, limits, (24, 24), pad=0.0), dt=DT)
plot_arm_map(pair_map, title="positions at q̇ = (0, 0.8, 0.8, 0, 0, 0) rad/s: " + pair.description)
{k: v for k, v in pair_map.counts().items() if v}"""),
    ("md", """## 5. Naive F_P vs compatible F_P' on the arm's azimuth

Per joint the command box is F_P ∩ F_V ∩ F_A (`joint_command_bounds`). With the naive position
constraint F_P (18)-(19) the box stays non-empty over the whole IVS set: the controller keeps
accepting commands toward the limit, and the box empties (condition (25)) only within one control
period of the limit, when braking is too late (no cell of this grid is that close). With the
compatible F_P' (26)-(29) the box is empty exactly where the stop (32) leaves the limits (outlined
in cyan): never in a certified cell, so a controller using F_P' never leaves the viable set.

Then an operator asks for full azimuth speed toward the upper limit, executed exactly
(`joint_closed_loop`, the other joints held): with F_P the joint passes the controller limit by
about v_max²/(2a) = 1.1 rad, with F_P' it stops at the controller limit (2.7 rad)."""),
    ("code", """q_cells, qdot_cells = free_map.slice.states(*np.meshgrid(*free_map.axes, indexing="ij"))
flat = lambda a: jnp.asarray(a.reshape(-1, scene.n))
instant_safe = ~np.isin(free_map.label, VIOLATING_LABELS)
empty = {}
for rule in ("naive", "compatible"):
    lb, ub = jax.vmap(lambda q, v: joint_command_bounds(limits, q, v, DT, position=rule))(
        flat(q_cells), flat(qdot_cells))
    empty[rule] = np.asarray(is_incompatible(lb, ub)[:, 0]).reshape(free_map.label.shape) & instant_safe
ivs = free_map.label == ArmRegion.STOP_LEAVES_LIMITS
for rule, e in empty.items():
    print(f"{rule:10s} box empty in {int(e.sum()):2d} of {int(instant_safe.sum())} instant-safe cells; "
          f"the IVS cells: {int(ivs.sum())}, the same cells: {bool((e == ivs).all())}")

push = lambda k, q, qd: jnp.zeros(scene.n).at[0].set(10.0 * limits.v_max[0])
start = jnp.zeros(scene.n).at[0].set(-1.0)
runs = {rule: joint_closed_loop(limits, start, jnp.zeros(scene.n), DT, 2500, push, position=rule)
        for rule in ("naive", "compatible")}
ax = plot_arm_map(free_map, title="azimuth: naive F_P vs compatible F_P' (exact execution, dt = 2 ms)")
ax.contour(*free_map.axes, empty["compatible"].T.astype(float), levels=[0.5], colors="c",
           linewidths=2.0)
handles = list(ax.get_legend().legend_handles)
handles.append(plt.Line2D([], [], color="c", lw=2.0, label="compatible F_P' ∩ F_V ∩ F_A empty"))
for (rule, trace), style in zip(runs.items(), ("r-", "b-")):
    line, = ax.plot(trace.q[:, 0], trace.qdot[:, 0], style, lw=2.2,
                    label=f"{rule} closed loop: max q = {float(trace.q[:, 0].max()):.3f} rad")
    handles.append(line)
ax.set_xlim(right=float(runs["naive"].q[:, 0].max()) + 0.1)   # where the naive loop ends
ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=8,
          frameon=False)
for rule, trace in runs.items():
    print(f"{rule:10s} max q = {float(trace.q[:, 0].max()):.4f} rad "
          f"(controller limit {hi[0]:.1f} rad, physical {float(limits.q_max[0]):.1f} rad)")"""),
    ("md", """## 6. Every label has a reason

`asb1_reason` holds the ASB's `Reason` per cell; `region_contours` gives the borders drawn above
as arrays (polylines in slice coordinates)."""),
    ("code", """from jaxsafe.asb import Reason
from jaxsafe.sweep.arm.boundaries import region_contours
print({Reason(r).name: int((rock_map.asb1_reason == r).sum()) for r in np.unique(rock_map.asb1_reason)})
[line.shape for line in region_contours(rock_map.axes, rock_map.label)["certified"]]"""),
]


ASB_STOPS = [
    ("md", """# ASB1 and ASB2 stops of a few candidates (Sect. 4.5)

Before a command is sent, the ASB check asks: if the robot brakes from the resulting e-state with
the maximum deceleration (32), does it stay inside the joint limits and e_c away from the
environment until it is at rest? ASB1 brakes with the full accelerations (Algorithm 1), ASB2 with
accelerations scaled by alpha (Algorithm 2's mixable ASB needs both): a gentler, longer stop.
This notebook checks a few candidates (`asb_check`, certified in continuous time) and draws their
stops in joint space and as clearance over time.

The scene is the arm and one rock (the pedestal pairs left out, a short compile)."""),
    ("code", """import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import functools

from jaxsafe.asb import Reason, asb_check, stop_horizon_steps
from jaxsafe.deceleration import stop_trajectory

DT = 0.01     # control period [s]
ALPHA = 0.5   # ASB2's acceleration scale"""),
    ("code", SCENE_CELL),
    ("md", """## The candidates and their verdicts

All start with the arm tilted 0.4 rad toward the rock and move the shoulder (j2) and the elbow (j3)."""),
    ("code", """names = ["slow toward", "medium toward", "fast toward", "fast away", "shoulder and elbow"]
q0 = np.tile([0.0, 0.4, 0.0, 0.0, 0.0, 0.0], (len(names), 1))
qdot0 = np.array([[0, 0.4, 0, 0, 0, 0], [0, 0.8, 0, 0, 0, 0], [0, 1.2, 0, 0, 0, 0],
                  [0, -1.2, 0, 0, 0, 0], [0, 0.7, 0.9, 0, 0, 0]], float)
# alpha is traced: one compile serves both stops (asb1_and_asb2_check does the same in one call)
check = jax.jit(functools.partial(asb_check, scene, limits))
res = {a: check(jnp.asarray(q0), jnp.asarray(qdot0), DT, a) for a in (1.0, ALPHA)}
for i, name in enumerate(names):
    r1, r2 = (Reason(int(res[a].reason[i])).name for a in (1.0, ALPHA))
    both = bool(res[1.0].safe[i] & res[ALPHA].safe[i])
    print(f"{name:20s} ASB1: {r1:10s} ASB2: {r2:10s} mixable ASB (both safe): {both}")"""),
    ("md", """## The stops in joint space

Each stop moves every joint monotonically to rest; ASB2's path is ASB1's stretched by 1/alpha
about the start. Shaded: shoulder-elbow positions (other joints at 0) closer than e_c to the rock.
Dots: where each stop comes to rest; crosses: the first violation the check found."""),
    ("code", """# the stops at every control period: (candidates, steps + 1, n) per alpha
stops = {a: np.asarray(jax.vmap(lambda q, v: stop_trajectory(
             limits, q, v, DT, stop_horizon_steps(limits, DT, a), a)[0])(jnp.asarray(q0), jnp.asarray(qdot0)))
         for a in (1.0, ALPHA)}
# shoulder-elbow positions (other joints at 0) for the shaded set
g2, g3 = np.meshgrid(np.linspace(-1.2, 2.0, 90), np.linspace(-1.5, 1.5, 90), indexing="ij")
grid_q = np.zeros(g2.shape + (scene.n,))
grid_q[..., 1], grid_q[..., 2] = g2, g3
# the arm-rock distance [m] of every position, in one compiled call
env = ~np.asarray(scene.pair_is_self)
clearance_at = jax.jit(jax.vmap(lambda q: jnp.min(scene.pair_distance_values(q)[env])))
every_q = np.concatenate([grid_q.reshape(-1, scene.n)] + [stops[a].reshape(-1, scene.n) for a in stops])
d_all = np.asarray(clearance_at(jnp.asarray(every_q)))
near = d_all[:g2.size].reshape(g2.shape)
clear = {}
start = g2.size
for a in stops:
    clear[a] = d_all[start:start + stops[a][..., 0].size].reshape(stops[a].shape[:2])
    start += stops[a][..., 0].size

fig, ax = plt.subplots(figsize=(7.5, 6), constrained_layout=True)
ax.contourf(g2, g3, near, levels=[-10, scene.clearance], colors=["0.8"])
ax.contour(g2, g3, near, levels=[scene.clearance], colors="0.4", linewidths=1)
colors = plt.cm.tab10(np.arange(len(names)))
for i, name in enumerate(names):
    for a, style in ((1.0, "-"), (ALPHA, "--")):
        path = stops[a][i]
        ax.plot(path[:, 1], path[:, 2], style, color=colors[i], lw=1.8,
                label=f"{name}, {'ASB1' if a == 1.0 else f'ASB2 (alpha = {ALPHA:g})'}")
        ax.plot(path[-1, 1], path[-1, 2], "o", color=colors[i], ms=5)
        t = float(res[a].violation_time[i])
        if np.isfinite(t):
            k = min(int(np.ceil(t / DT)), len(path) - 1)
            ax.plot(path[k, 1], path[k, 2], "x", color="k", ms=8, mew=2)
ax.plot(q0[0, 1], q0[0, 2], "ks", ms=6, label="start")
ax.plot([], [], "x", color="k", ms=8, mew=2, label="first violation found")
ax.plot([], [], "s", color="0.8", ms=10, label=f"closer than e_c = {scene.clearance:g} m to the rock")
ax.set_xlabel("q of j2_shoulder [rad]")
ax.set_ylabel("q of j3_elbow [rad]")
ax.set_title(f"ASB1 (solid) and ASB2 (dashed) stops, dt = {DT * 1e3:g} ms")
ax.legend(fontsize=7, loc="upper left", ncol=1);"""),
    ("md", """## Clearance over time

The smallest distance from the arm to the rock along each stop [m], sampled at every control
period (the certified check also covers the time between samples). A stop is safe while the
curve stays above e_c (dotted) until rest."""),
    ("code", """fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True, constrained_layout=True)
for ax, a in zip(axes, (1.0, ALPHA)):
    r = res[a]
    for i, name in enumerate(names):
        d = clear[a][i]
        t = np.arange(len(d)) * DT
        k_end = int(np.ceil(float(r.stop_time[i]) / DT - 1e-9))
        ax.plot(t[:k_end + 1], d[:k_end + 1], color=colors[i],
                label=f"{name}: {Reason(int(r.reason[i])).name.lower()}")
    ax.axhline(scene.clearance, color="k", ls=":", lw=1, label=f"e_c = {scene.clearance:g} m")
    ax.set_xlabel("time since the stop began [s]")
    ax.set_title("ASB1 (full deceleration)" if a == 1.0 else f"ASB2 (alpha = {ALPHA:g})")
    ax.legend(fontsize=7)
axes[0].set_ylabel("distance arm-rock [m]");"""),
]


def main():
  for name, cells in (("ivs_arm.ipynb", IVS_ARM), ("asb_stops.ipynb", ASB_STOPS)):
    nbf.write(notebook(cells), NOTEBOOKS / name)
    print("wrote", NOTEBOOKS / name)


if __name__ == "__main__":
  main()
