"""Distance kernels between MuJoCo geom primitives (see ``jaxsafe.geometry``).

Modules:
  closed_form: exact point/segment cores vs sphere, capsule, box, plane, cylinder.
  polytope: box-box (feature pairs when separated, separating axes when not).
  convex: GJK + support-function refinement for the remaining convex pairs.
  support: exact support functions of every primitive.
"""
