"""derive: the symbolic stage of pvtol.

From the Lagrangian (1) of the PVTOL aircraft with an inverted pendular load
to the control scheme of Section 3, in sympy; ``python -m derive`` (``make
derive``) emits every result as a casadi.Function into ``generated/``.
"""

#: Versions the generated files are written with (pinned in pyproject.toml).
PINNED = {"sympy": "1.14.0", "casadi": "3.8.2"}
