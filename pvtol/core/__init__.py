"""The core of the runtime: the generated functions, the controllers and their gains, the checks of input.

Imports the contract only.
"""
