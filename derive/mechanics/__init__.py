"""The mechanics: from the Lagrangian (1) to the reduced model (18)-(24), its tangent linearization (25)-(27),
the full linearization (A1)-(A3), and the flat output of the horizontal-pendulum subsystem (33)-(38)."""
