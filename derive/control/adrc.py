"""The ADRC law of a second-order error channel, (16) and (31).

For a tracking error with e'' = b u + D (b derived from the model, D the
lumped disturbance) and an ESO estimate (e_1, e_2^, D_1^) of (15)/(30), the law

    u = (-k_1 e_1 - k_2 e_2^ - D_1^) / b

gives e'' + k_2 e' + k_1 e = D - D_1^, which is (17). ``e_1`` is measured and
used instead of its estimate, as in the paper.
"""


def adrc_law(e_1, e_2_hat, D_hat, b, k_1, k_2):
    """The control input u of the law above."""
    return (-k_1 * e_1 - k_2 * e_2_hat - D_hat) / b
