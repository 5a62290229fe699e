"""Input-output linearisation of the depth output (thesis 4.2): Lie derivatives of y = x1 in
the original coordinates, the normal-form map T(x) of 4.11-4.12 and its inverse 4.13-4.16.

    y    = h(x)     = x1
    y'   = Lf h     = x3 cos x2 - u sin x2                         (xi2)
    y''  = Lf^2 h + Lg Lf h d,   Lg Lf h = B31 cos x2               (relative degree 2)
    Lf^2 h = -(x3 sin x2 + u cos x2) x4 + cos x2 (A31 x3 + A32 x4)

A feedback-linearising law d = (v - Lf^2 h) / (Lg Lf h) gives xi1'' = v; it divides by
cos(pitch) and cancels the zero dynamics (eta), which must then be stable (minimum phase).
"""

from __future__ import annotations

import math

import numpy as np

from auv_model.model import DivingPlaneModel


def lie_derivatives(model: DivingPlaneModel, x: np.ndarray) -> tuple[float, float, float]:
    """(Lf h, Lf^2 h, Lg Lf h) at x."""
    _, theta, w, q = (float(v) for v in x)
    c, s = math.cos(theta), math.sin(theta)
    lf_h = w * c - model.u * s
    lf2_h = -(w * s + model.u * c) * q + c * (model.A31 * w + model.A32 * q)
    lg_lf_h = model.B31 * c
    return lf_h, lf2_h, lg_lf_h


def to_normal_form(model: DivingPlaneModel, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """T(x) of thesis 4.11: (eta, xi) with eta = [x2, x3/B31 - x4/B41], xi = [x1, Lf h]."""
    z, theta, w, q = (float(v) for v in x)
    eta = np.array([theta, w / model.B31 - q / model.B41])
    xi = np.array([z, w * math.cos(theta) - model.u * math.sin(theta)])
    return eta, xi


def from_normal_form(model: DivingPlaneModel, eta: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """T^-1 (thesis 4.13-4.16): x from (eta, xi); defined for |eta1| < pi/2."""
    theta = float(eta[0])
    w = float(xi[1]) / math.cos(theta) + model.u * math.tan(theta)          # (4.15)
    q = model.B41 * (w / model.B31 - float(eta[1]))                         # (4.16)
    return np.array([float(xi[0]), theta, w, q])


def normal_form_coefficients(model: DivingPlaneModel) -> dict[str, float]:
    """C1..C15 of thesis A.2 with three errata, found by checking the form against the chain
    rule dT/dt = (dT/dx) f (tests/test_core_normal_form.py):
    - (4.22): the tan(eta1) term of eta2' is C5 tan(eta1) with C5 = C4 u, not C5 u tan(eta1);
    - C7 lacks -u B41/B31: the x4 (-u sec eta1) product of Lf^2 h gives -(B41/B31) u xi2 sec^2,
      of which (4.20) keeps only the tan^2 part (the line above 4.20 still has the term);
    - C8 lacks u on A32 B41/B31: x3 = xi2 sec + u tan makes every sin(eta1) term carry u.
    Kept as an independent check of the Lie-derivative form; the two agree to rounding."""
    a31, a32, a41, a42 = model.A31, model.A32, model.A41, model.A42
    b31, b41, u = model.B31, model.B41, model.u
    c = {'C1': b41 / b31, 'C3': b41}
    c['C2'] = c['C1'] * u
    c['C4'] = a31 / b31 - a41 / b41 + a32 * b41 / b31 ** 2 - a42 / b31
    c['C5'] = c['C4'] * u
    c['C6'] = a32 * b41 / b31 - a42
    c['C7'] = a31 + a32 * b41 / b31 - u * b41 / b31                 # erratum: - u B41/B31
    c['C8'] = u * (a31 + a32 * b41 / b31) - b41 * u ** 2 / b31      # erratum: u on A32 term
    c['C9'] = b41 * u - a32 * b41
    c['C10'] = b41 * u
    c['C11'] = b41 * u ** 2 / b31
    c['C12'] = 2.0 * b41 * u / b31
    c['C13'] = b41
    c['C14'] = b41 / b31
    c['C15'] = b31
    return c


def normal_form_rhs(model: DivingPlaneModel, eta: np.ndarray, xi: np.ndarray,
                    d: float) -> tuple[np.ndarray, np.ndarray]:
    """(eta', xi') of thesis 4.22 in the C1..C15 form (with the C5 erratum)."""
    c = normal_form_coefficients(model)
    e1, e2 = float(eta[0]), float(eta[1])
    x2 = float(xi[1])
    sec, tan, sin, cos = 1.0 / math.cos(e1), math.tan(e1), math.sin(e1), math.cos(e1)
    eta_dot = np.array([
        c['C1'] * x2 * sec + c['C2'] * tan - c['C3'] * e2,
        c['C4'] * x2 * sec + c['C5'] * tan - c['C6'] * e2,
    ])
    xi2_dot = (c['C7'] * x2 + c['C8'] * sin + c['C9'] * e2 * cos + c['C10'] * e2 * sin * tan
               - c['C11'] * sin * tan ** 2 - c['C12'] * x2 * tan ** 2
               + c['C13'] * e2 * x2 * tan - c['C14'] * x2 ** 2 * tan * sec
               + c['C15'] * cos * d)
    return eta_dot, np.array([x2, xi2_dot])
