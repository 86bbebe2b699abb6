#!/usr/bin/env python3
"""Writes the spec of a planar n-link arm in a vertical plane from its energies (issue 19's scaling study).

Point masses m at the link ends, links of length l, relative joint angles q_i (q_1 from the horizontal), one torque per joint,
viscous joint friction; the kinetic energy is written with absolute link angles th_a = q_1 + ... + q_a:
T = sum_i m/2 |v_i|^2, |v_i|^2 = sum_{a,b <= i} l^2 cos(th_a - th_b) om_a om_b. Usage: nlink_arm.py N [explicit|implicit] > models/arm_N.toml
"""
import sys


def spec(n: int, inverse: str | None = None) -> str:
    out = [f'doc = "Planar {n}-link arm from its energies (tools/nlink_arm.py): point masses m at the link ends, links of length l, relative joint angles, a torque and viscous friction at every joint; outputs the joint angles."', "", "[parameters]",
           "m = 1.0     # mass at each link end [kg] (assumed)", "l = 0.5     # link length [m] (assumed)", "g = 9.81    # gravity [m/s^2]", "c = 0.05    # joint friction [N m s/rad] (assumed)", "", "[coordinates]"]
    out += [f'q{i} = "joint {i} angle [rad]"' for i in range(1, n + 1)]
    out += ["", "[velocities]"] + [f'q{i} = "w{i}"' for i in range(1, n + 1)]
    out += ["", "[inputs]"] + [f'tau{i} = "joint {i} torque [N m]"' for i in range(1, n + 1)]
    out += ["", "[definitions]"]
    for a in range(1, n + 1):
        out.append(f'th{a} = "{" + ".join(f"q{k}" for k in range(1, a + 1))}"')
        out.append(f'om{a} = "{" + ".join(f"w{k}" for k in range(1, a + 1))}"')
    terms = []
    for i in range(1, n + 1):
        sq = []
        for a in range(1, i + 1):
            sq.append(f"om{a}^2")
            for b in range(1, a):
                sq.append(f"2*cos(th{a} - th{b})*om{a}*om{b}")
        out.append(f'v{i}sq = "{" + ".join(sq)}"')
        terms.append(f"v{i}sq")
    out += ["", "[lagrangian]", f'kinetic = "m*l^2*({" + ".join(terms)})/2"']
    if inverse:
        out.append(f'inverse = "{inverse}"')
    heights = [f"{n - a + 1}*sin(th{a})" for a in range(1, n + 1)]
    out.append(f'potential = "m*g*l*({" + ".join(heights)})"')
    out.append(f'dissipation = "c*({" + ".join(f"w{i}^2" for i in range(1, n + 1))})/2"')
    out += ["", "[forces]"] + [f'q{i} = "tau{i}"' for i in range(1, n + 1)]
    out += ["", "[outputs]"] + [f'y{i} = "q{i}"' for i in range(1, n + 1)]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    sys.stdout.write(spec(int(sys.argv[1]), sys.argv[2] if len(sys.argv) > 2 else None))
