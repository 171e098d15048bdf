"""The emitters: sympy and CasADi expressions printed as Python modules that build casadi.Functions, as the C
of the Monte Carlo kernels (from the C templates in templates/), and as plain numpy; and the atomic writer of
generated/. They know the model's symbols (mechanics) and nothing of the control design."""
