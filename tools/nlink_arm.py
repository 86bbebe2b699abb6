#!/usr/bin/env python3
"""Writes the spec of a planar n-link arm in a vertical plane from its energies (issue 19's scaling study).

Point masses m at the link ends, links of length l, relative joint angles q_i (q_1 from the horizontal), one torque per joint,
viscous joint friction; the kinetic energy is written with absolute link angles th_a = q_1 + ... + q_a:
T = sum_i m/2 |v_i|^2, |v_i|^2 = sum_{a,b <= i} l^2 cos(th_a - th_b) om_a om_b. Usage: nlink_arm.py N [explicit|implicit] > models/arm_N.toml

`links(n, writing)` (issue 34) writes the arm with distinct link parameters (mass m_i, length l_i, centre of mass at c_i along the link,
inertia J_i about the centre) in one of two writings of the same T: "components", as one writes it from a drawing, from the centre-of-mass
velocity components, T = sum_i m_i (vx_i^2 + vy_i^2)/2 + J_i om_i^2/2; or "hand", with the identities already applied,
vx_i^2 + vy_i^2 = sum_{a,b <= i} r_a r_b cos(th_a - th_b) om_a om_b (r_a = l_a below link i, c_i for link i itself).
Usage: nlink_arm.py --links N components|hand [explicit|implicit]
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


def links(n: int, writing: str = "components", inverse: str | None = None) -> str:
    assert writing in ("components", "hand"), writing
    out = [f'doc = "Planar {n}-link arm with distinct links (tools/nlink_arm.py --links {n} {writing}): link i has mass m_i, length l_i, its centre of mass c_i from its joint and inertia J_i about it; relative joint angles, a torque and viscous friction at every joint; T written {"from the centre-of-mass velocity components" if writing == "components" else "with cos(th_a - th_b) by hand"}."', "", "[parameters]"]
    for i in range(1, n + 1):
        m, l = 1.0 + 0.1 * i, 0.5 + 0.05 * i
        out += [f"m{i} = {m:.2f}", f"l{i} = {l:.3f}", f"c{i} = {0.45 * l:.4f}", f"J{i} = {m * l * l / 12:.5f}"]
    out += ["g = 9.81", "d = 0.05", "", "[coordinates]"]
    out += [f'q{i} = "joint {i} angle [rad]"' for i in range(1, n + 1)]
    out += ["", "[velocities]"] + [f'q{i} = "w{i}"' for i in range(1, n + 1)]
    out += ["", "[inputs]"] + [f'tau{i} = "joint {i} torque [N m]"' for i in range(1, n + 1)]
    out += ["", "[definitions]"]
    for a in range(1, n + 1):
        out.append(f'th{a} = "{" + ".join(f"q{k}" for k in range(1, a + 1))}"')
        out.append(f'om{a} = "{" + ".join(f"w{k}" for k in range(1, a + 1))}"')
    kin, heights = [], []
    for i in range(1, n + 1):
        r = [(f"l{a}", a) for a in range(1, i)] + [(f"c{i}", i)]
        if writing == "components":
            # The joint's velocity, then the centre's: what one reads off the drawing.
            if i > 1:
                out.append(f'jx{i} = "{f"jx{i - 1} - " if i > 2 else "-"}l{i - 1}*sin(th{i - 1})*om{i - 1}"')
                out.append(f'jy{i} = "{f"jy{i - 1} + " if i > 2 else ""}l{i - 1}*cos(th{i - 1})*om{i - 1}"')
            out.append(f'vx{i} = "{f"jx{i} - " if i > 1 else "-"}c{i}*sin(th{i})*om{i}"')
            out.append(f'vy{i} = "{f"jy{i} + " if i > 1 else ""}c{i}*cos(th{i})*om{i}"')
            kin.append(f"m{i}*(vx{i}^2 + vy{i}^2)/2 + J{i}*om{i}^2/2")
        else:
            sq = []
            for x, (ra, a) in enumerate(r):
                sq.append(f"{ra}^2*om{a}^2")
                for rb, b in r[:x]:
                    sq.append(f"2*{ra}*{rb}*cos(th{a} - th{b})*om{a}*om{b}")
            out.append(f'v{i}sq = "{" + ".join(sq)}"')
            kin.append(f"m{i}*v{i}sq/2 + J{i}*om{i}^2/2")
        heights.append(f"m{i}*({' + '.join(f'{ra}*sin(th{a})' for ra, a in r)})")
    out += ["", "[lagrangian]", f'kinetic = "{" + ".join(kin)}"']
    if inverse:
        out.append(f'inverse = "{inverse}"')
    out.append(f'potential = "g*({" + ".join(heights)})"')
    out.append(f'dissipation = "d*({" + ".join(f"w{i}^2" for i in range(1, n + 1))})/2"')
    out += ["", "[forces]"] + [f'q{i} = "tau{i}"' for i in range(1, n + 1)]
    out += ["", "[outputs]"] + [f'y{i} = "q{i}"' for i in range(1, n + 1)]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    if sys.argv[1] == "--links":
        sys.stdout.write(links(int(sys.argv[2]), sys.argv[3], sys.argv[4] if len(sys.argv) > 4 else None))
    else:
        sys.stdout.write(spec(int(sys.argv[1]), sys.argv[2] if len(sys.argv) > 2 else None))
