"""The bending strain the paper's case 1 asks of its backbone, against what backbone materials
take elastically (docs/plant-model.md, "Which backbone the numbers fit").

    python docs/scripts/backbone_strain.py

Case 1's reference reaches theta_2 = 0.3 + 1 = 1.3 rad on a 0.3 m section: at constant curvature
kappa = theta/l, and the surface strain of a round wire of diameter d is kappa d/2. The material
values are typical handbook figures (stated here, not measured): the elastic strain limit is the
yield (0.2 % proof) stress over E for the steels, the recoverable strain for superelastic NiTi.
For NiTi the wire that keeps the paper's stiffness E I is thicker, (E_steel/E_NiTi)^(1/4) times.
"""

THETA_MAX, LENGTH, D, E = 1.3, 0.3, 3e-3, 2.1e11

# name: (Young's modulus [Pa], elastic strain limit [1])
MATERIALS = {
    "stainless steel 304, annealed": (1.93e11, 215e6 / 1.93e11),
    "stainless spring wire 17-7PH": (2.04e11, 1.3e9 / 2.04e11),
    "music wire (ASTM A228), 3 mm": (2.07e11, 1.6e9 / 2.07e11),
    "superelastic NiTi (austenite)": (6.0e10, 0.06),
}


def main() -> None:
    kappa = THETA_MAX / LENGTH
    print(f"curvature {kappa:.2f} 1/m; the paper's wire (d = {1e3 * D:g} mm, E = {E:.3g} Pa): "
          f"surface strain {100 * kappa * D / 2:.2f} %, stress {E * kappa * D / 2 / 1e9:.2f} GPa")
    for name, (modulus, limit) in MATERIALS.items():
        d = D * (E / modulus) ** 0.25  # the diameter that keeps E I
        strain = kappa * d / 2
        print(f"{name:<32} E = {modulus:.3g} Pa, d for the paper's E I {1e3 * d:.2f} mm: strain {100 * strain:.2f} % "
              f"against its elastic limit {100 * limit:.2f} % ({strain / limit:.2f} of it)")


if __name__ == "__main__":
    main()
