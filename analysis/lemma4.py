"""Lemma 4: with V = x_c' X^-1 x_c and brief connectivity losses (5) with
alpha < lambda_c / (lambda_c + lambda_d),
V(t) <= V(0) exp(-lambda t) exp((1 - alpha)(lambda_c + lambda_d) T0),
lambda = (1 - alpha) lambda_c - alpha lambda_d; ||x_c|| decays at lambda / 2.
"""

from __future__ import annotations


def lemma4_bound(lambda_c: float, lambda_d: float) -> float:
    """The largest connectivity-loss rate alpha Lemma 4 allows: lambda_c / (lambda_c + lambda_d)."""
    return lambda_c / (lambda_c + lambda_d)


def lemma4_rate(lambda_c: float, lambda_d: float, alpha: float) -> float:
    """lambda = (1 - alpha) lambda_c - alpha lambda_d [1/s]: V's decay rate (||x_c||: lambda/2)."""
    return (1 - alpha) * lambda_c - alpha * lambda_d
