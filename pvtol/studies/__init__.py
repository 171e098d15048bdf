"""The studies: the paper's scenario, Monte Carlo, analysis at hover, state space, margins, stability maps,
step-size convergence, tuning and sweeps.

Import the contract, the core and the engines (and each other, without a circle).
"""
