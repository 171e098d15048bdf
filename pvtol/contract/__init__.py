"""The contract between the generator (derive/) and the runtime: sympy-free, imported by both.

``rk4``: the fixed-step RK4 chunks and monitored indices built over a generated closed loop; ``assumptions``: the
assumptions and design files, their schema and rules, and the hashes that tie generated/ to them;
``kernel_symbols``: the names and lane layout of the C entry points the generator writes and the engines load;
``templates``: the C templates of both, filled strictly (every placeholder given a value, every value used).
"""
