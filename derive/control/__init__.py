"""The control design of Section 3: the ESOs and ADRC laws of the three loops, the sliding-mode comparison,
the reference and crosswind of Section 4, the closed loops, their loop-breaking points, and the whole scheme as
functions to emit."""
