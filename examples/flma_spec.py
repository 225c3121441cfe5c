"""
The FLMA (Section 2) as a design SPEC: x = [th1, th1', ..., th4'], sigma_i = th_i + th_i'.

f and g are built with sympy from the same derivation as flma_ros.arm.flma:
D from the Jacobians (eq. 25), C from the Christoffel symbols of D, g = dE_P/dq.
"""

import sympy as sp

L = (1.0, 1.0, 1.0, 1.0)     # Section 2
R = (0.25, 0.25, 0.25, 0.25)
M = (1.0, 1.0, 1.0, 1.0)
INERTIA = (1.0, 1.0, 1.0, 1.0)
GRAVITY = 9.8
Y = sp.pi / 6

x = sp.symbols('x1:9')
q, qd = sp.Matrix(x[0::2]), sp.Matrix(x[1::2])
c, s = sp.cos, sp.sin
angles = (q[1], q[1] + q[2], q[1] + q[2] + q[3])
positions = [sp.Matrix([0, 0, R[0]])]
heights = []
for i in (1, 2, 3):
    rho = sum(L[k + 1] * c(angles[k]) for k in range(i - 1)) + R[i] * c(angles[i - 1])
    z = L[0] + sum(L[k + 1] * s(angles[k]) for k in range(i - 1)) + R[i] * s(angles[i - 1])
    positions.append(sp.Matrix([rho * c(q[0]), rho * s(q[0]), z]))
rotation = [sp.Matrix([[1, 0, 0, 0]]), sp.Matrix([[1, 0, 0, 0], [0, 1, 0, 0]]),
            sp.Matrix([[1, 0, 0, 0], [0, 1, 1, 0]]), sp.Matrix([[1, 0, 0, 0], [0, 1, 1, 1]])]
D = sp.zeros(4, 4)
for i in range(4):
    jv = positions[i].jacobian(q)
    D += M[i] * jv.T * jv + INERTIA[i] * rotation[i].T * rotation[i]   # isotropic I_i
D = D.applyfunc(sp.simplify)
potential = GRAVITY * sum(M[i] * positions[i][2] for i in range(4))
gravity = sp.Matrix([sp.diff(potential, qk) for qk in q])
coriolis_torque = sp.Matrix([
    sum(sp.Rational(1, 2) * (sp.diff(D[i, j], q[k]) + sp.diff(D[i, k], q[j])
                             - sp.diff(D[j, k], q[i])) * qd[j] * qd[k]
        for j in range(4) for k in range(4)) for i in range(4)])
block = D[1:, 1:]
D_inv = sp.diag(1 / D[0, 0], block.adjugate() / block.det())
acceleration = -D_inv * (coriolis_torque + gravity)

f = []
for i in range(4):
    f += [qd[i], acceleration[i]]
g = []
for j in range(4):
    column = [0] * 8
    for i in range(4):
        column[2 * i + 1] = D_inv[i, j]
    g.append(column)

SPEC = {
    'states': list(x),
    'f': f,
    'g': g,
    'outputs': [x[2 * i] + x[2 * i + 1] for i in range(4)],                 # eqs. (113)-(116)
    'reference': [Y] * 4,
    'disturbance': [[1, 0, 0, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0, 0, 0]],   # eqs. (111)-(112)
    'disturbance_bound': 2 ** 0.5,
    'eta': [x[2 * i] - Y for i in range(4)],                                # eqs. (135)-(138)
    'j_non': {'omega1': 1, 'omega2': 1, 'omega3': 2, 'alpha_x': 0.125, 'm_non': 1},
    'eps': 0.01,
    'alpha': [[50.0]] * 4,
    'k_gain': 2000.0,
}
