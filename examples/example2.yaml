# Example 2 of the paper (eqs. 263-266): y = x1 tracks sin t under w = 0.1 sin t.
states: [x1, x2]
f: [atan(x2), 0]
g: [[0, 1]]
outputs: [x1]
reference: [sin(t)]
disturbance: [[1, 0]]
disturbance_bound: 0.1
# eq. (266): u = (1 + x2^2) [-sin t - 52 (x1 - sin t + atan x2 - cos t)], i.e. with
# eps = 1 the gains alpha_1 = alpha_2 = 52.
eps: 1.0
alpha: [[52, 52]]
k_gain: 2000
