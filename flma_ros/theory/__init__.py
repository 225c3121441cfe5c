"""
Theory: what the paper proves and designs, evaluated (no rclpy).

``theorem1``: Theorem 1's conditions, constants and bounds for a design;
``design``: the paper's six-step algorithm for any input-affine system;
``example2``: the paper's Example 2, the scalar system of eqs. (261)-(266).
"""
