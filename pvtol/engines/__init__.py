"""The engines: evaluation paths of a closed loop (CasADi virtual machine, compiled C, SIMD Monte Carlo kernels,
the numpy reference loop) and the crosswind generator.

Import the contract and the core only.
"""
