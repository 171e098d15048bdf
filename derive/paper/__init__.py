"""The paper as printed: its equations transcribed, its printed sliding-mode gains against LQR, and the
equations report generated/EQUATIONS.md that compares them with the derivation."""
