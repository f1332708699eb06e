# Planned ground reaction force of one stance foot during one contact phase.
string foot             # "hind" or "front"
float64[2] contact      # [m] planned contact point (x, z) in the world frame (x forward, z up)
BezierCurve fx          # [N] horizontal GRF, Bezier on the phase's [0, duration]
BezierCurve fz          # [N] vertical GRF, Bezier on the phase's [0, duration]
