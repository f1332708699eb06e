"""Ground-reaction-force distribution among the stance feet (floats, per tick)."""
from __future__ import annotations


def friction_clamp(fx: float, fz: float, mu: float) -> tuple[float, float]:
    if fz <= 0.0:
        return 0.0, 0.0
    lim = mu * fz
    return (lim if fx > lim else (-lim if fx < -lim else fx)), fz


def distribute_two_feet(fx: float, fz: float, mom: float, dxf: float, dzf: float, dxh: float, dzh: float):
    """Two-foot GRFs (fxf, fzf, fxh, fzh) with sum (fx, fz) and moment ``mom`` about the CoM,
    minimum-norm deviation from the even split (A u = b, u = u0 + Aᵀ (A Aᵀ)⁻¹ (b − A u0))."""
    u0 = (0.5 * fx, 0.5 * fz, 0.5 * fx, 0.5 * fz)
    # rows: [1 0 1 0], [0 1 0 1], [-dzf dxf -dzh dxh]
    r3 = (-dzf, dxf, -dzh, dxh)
    m0 = r3[0] * u0[0] + r3[1] * u0[1] + r3[2] * u0[2] + r3[3] * u0[3]
    e = (0.0, 0.0, mom - m0)              # the even split already meets the sums
    # A A^T
    a13 = -dzf - dzh
    a23 = dxf + dxh
    a33 = dzf * dzf + dxf * dxf + dzh * dzh + dxh * dxh
    # solve [[2,0,a13],[0,2,a23],[a13,a23,a33]] y = e (e1 = e2 = 0)
    det = 2.0 * (2.0 * a33 - a23 * a23) - a13 * (2.0 * a13)   # expansion along the first row
    if abs(det) < 1e-12:
        return u0
    y3 = e[2] * 4.0 / det
    y1 = -a13 * y3 / 2.0
    y2 = -a23 * y3 / 2.0
    return (u0[0] + y1 + r3[0] * y3, u0[1] + y2 + r3[1] * y3,
            u0[2] + y1 + r3[2] * y3, u0[3] + y2 + r3[3] * y3)
