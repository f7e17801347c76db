"""Distance kernels between MuJoCo geom primitives (API: ``jaxsafe.distance.geometry``).

Modules:
  closed_form: exact point/segment cores (sphere, capsule) vs sphere, capsule,
    box, plane, cylinder (sphere only); plane vs any support function.
  polytope: box-box (closest feature pairs when separated, the 15 separating
    axes -- exact for zonotopes -- when penetrating).
  capsule_cylinder: exact capsule-cylinder signed distance from the pair's
    structure (the two kink circles and the cap normals; the bisection of
    segment_cylinder for the axis outside the solid).
  convex: GJK + separating-direction search for the remaining convex pairs
    (cylinder vs box/cylinder, ellipsoid vs everything).
  support: exact support functions of every primitive.
  segment_cylinder: fast conservative segment-cylinder and segment-box kernels
    (bisection along the capsule axis) behind ``geometry.geom_clearance``:
    exact when the segment is outside the solid, a negative upper bound of
    the signed distance when it enters it.

Where MuJoCo C (3.17) differs from the exact signed distance (measured, see
tests/test_geometry.py):
  * capsule-box: once the capsule's axis segment enters the box, mjc_CapsuleBox
    reports a depth smaller than the minimal separating translation (e.g. a
    capsule of radius 0.1 lying inside a unit cube 0.3 from a face: MuJoCo
    -0.3, exact -0.4). We return the exact value (more negative).
  * box-box: when one box contains the other MuJoCo returns 0.0; exact values
    otherwise.
  * pairs MuJoCo solves with its general convex solver (nativeccd GJK/EPA:
    anything with an ellipsoid, cylinder-capsule/box/cylinder): separated
    distances agree to ~1e-7 m; EPA penetration depths are approximations
    (errors up to ~1e-3 m measured for sphere-ellipsoid in deep
    penetration); tests use a brute-force reference there.
"""
