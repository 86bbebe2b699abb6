#!/usr/bin/env python3
"""Writes the spec of the n-link pendulum on a cart, the system of SymPy's `sympy.physics.mechanics.models.n_link_pendulum_on_cart`
(issue 34's scaling benchmark): a cart of mass m0 at position q0 pushed by a force F, n massless links of length l_i with point masses m_i
at their ends, absolute link angles q_i from the upward vertical (link i points along (-sin q_i, cos q_i)), gravity g; one input, the cart
position as the output.

Two writings of the same T: "components" (from the point masses' velocity components, as one writes it from a drawing,
vx_i = u0 - sum_{k<=i} l_k cos(q_k) u_k, vy_i = -sum_{k<=i} l_k sin(q_k) u_k) and "hand" (the identities applied:
vx_i^2 + vy_i^2 = u0^2 - 2 u0 sum_k l_k cos(q_k) u_k + sum_{a,b} l_a l_b cos(q_a - q_b) u_a u_b).
Usage: pendulum_cart.py N [components|hand] > cart_N.toml
"""
import sys


def spec(n: int, writing: str = "components") -> str:
    assert writing in ("components", "hand"), writing
    out = [f'doc = "{n}-link pendulum on a cart (tools/pendulum_cart.py {n} {writing}; the system of SymPy\'s n_link_pendulum_on_cart): point masses on massless links, absolute angles from upright, a force on the cart."', "",
           "[parameters]", "m0 = 1.0", "g = 9.81"]
    for i in range(1, n + 1):
        out += [f"m{i} = {0.1 + 0.01 * i:.2f}", f"l{i} = {0.2 + 0.01 * i:.2f}"]
    out += ["", "[coordinates]", 'q0 = "cart position [m]"'] + [f'q{i} = "link {i} angle from upright [rad]"' for i in range(1, n + 1)]
    out += ["", "[velocities]"] + [f'q{i} = "u{i}"' for i in range(0, n + 1)]
    out += ["", "[inputs]", 'F = "force on the cart [N]"', "", "[definitions]"]
    kin, heights = ["m0*u0^2/2"], []
    for i in range(1, n + 1):
        if writing == "components":
            out.append(f'vx{i} = "{f"vx{i - 1}" if i > 1 else "u0"} - l{i}*cos(q{i})*u{i}"')
            out.append(f'vy{i} = "{f"vy{i - 1} " if i > 1 else ""}- l{i}*sin(q{i})*u{i}"')
            kin.append(f"m{i}*(vx{i}^2 + vy{i}^2)/2")
        else:
            sq = ["u0^2"]
            for a in range(1, i + 1):
                sq.append(f"- 2*l{a}*cos(q{a})*u0*u{a}")
                sq.append(f"+ l{a}^2*u{a}^2")
                for b in range(1, a):
                    sq.append(f"+ 2*l{a}*l{b}*cos(q{a} - q{b})*u{a}*u{b}")
            out.append(f'v{i}sq = "{" ".join(sq)}"')
            kin.append(f"m{i}*v{i}sq/2")
        out.append(f'y{i} = "{f"y{i - 1} + " if i > 1 else ""}l{i}*cos(q{i})"')
        heights.append(f"m{i}*y{i}")
    out += ["", "[lagrangian]", f'kinetic = "{" + ".join(kin)}"', f'potential = "g*({" + ".join(heights)})"']
    out += ["", "[forces]", 'q0 = "F"', "", "[outputs]", 'x = "q0"']
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    sys.stdout.write(spec(int(sys.argv[1]), sys.argv[2] if len(sys.argv) > 2 else "components"))
