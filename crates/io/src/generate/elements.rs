//! Element stiffness and consistent mass matrices of 3D linear elasticity.
//!
//! ```
//! use femor_io::generate::elements::{hex20_matrices, Material};
//! let mat = Material { e: 210e9, nu: 0.3, rho: 7850.0 };
//! let (k, m) = hex20_matrices([0.1, 0.1, 0.1], &mat);
//! assert_eq!(k.len(), 60 * 60);
//! let total: f64 = (0..20).flat_map(|i| (0..20).map(move |j| (i, j))).map(|(i, j)| m[(3 * i) * 60 + 3 * j]).sum();
//! assert!((total - 7850.0 * 1e-3).abs() < 1e-12);
//! ```
//!
//! DOF order inside an element: node-major, (ux, uy, uz) per node; matrices are dense
//! row-major `Vec<f64>` of size (3·nodes)². Both elements are integrated exactly:
//! the 20-node serendipity brick with 3×3×3 Gauss points (its shape functions have degree
//! 2 per direction, products degree 4), the straight-sided 10-node tetrahedron in
//! barycentric coordinates with the closed form ∫ L₁ᵃL₂ᵇL₃ᶜL₄ᵈ dV = 6V·a!b!c!d!/(a+b+c+d+3)!.

/// Isotropic linear-elastic material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Young's modulus (Pa).
    pub e: f64,
    /// Poisson's ratio.
    pub nu: f64,
    /// Density (kg/m³).
    pub rho: f64,
}

impl Material {
    /// Lamé parameters (λ, μ).
    pub fn lame(&self) -> (f64, f64) {
        let lambda = self.e * self.nu / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu));
        let mu = self.e / (2.0 * (1.0 + self.nu));
        (lambda, mu)
    }
}

/// Reference coordinates of the 20 brick nodes: 8 corners (z = −1 face first, counter-
/// clockwise), then the 12 edge midpoints.
pub const HEX20_NODES: [[i8; 3]; 20] = [
    [-1, -1, -1],
    [1, -1, -1],
    [1, 1, -1],
    [-1, 1, -1],
    [-1, -1, 1],
    [1, -1, 1],
    [1, 1, 1],
    [-1, 1, 1],
    [0, -1, -1],
    [1, 0, -1],
    [0, 1, -1],
    [-1, 0, -1],
    [0, -1, 1],
    [1, 0, 1],
    [0, 1, 1],
    [-1, 0, 1],
    [-1, -1, 0],
    [1, -1, 0],
    [1, 1, 0],
    [-1, 1, 0],
];

/// Shape functions and their reference derivatives of the serendipity brick at (ξ, η, ζ).
fn hex20_shape(x: [f64; 3]) -> ([f64; 20], [[f64; 3]; 20]) {
    let mut n = [0.0; 20];
    let mut d = [[0.0; 3]; 20];
    for (a, c) in HEX20_NODES.iter().enumerate() {
        let c = [c[0] as f64, c[1] as f64, c[2] as f64];
        let zero = c.iter().position(|&v| v == 0.0);
        match zero {
            None => {
                let f = [1.0 + x[0] * c[0], 1.0 + x[1] * c[1], 1.0 + x[2] * c[2]];
                let s = x[0] * c[0] + x[1] * c[1] + x[2] * c[2] - 2.0;
                n[a] = 0.125 * f[0] * f[1] * f[2] * s;
                for k in 0..3 {
                    let (p, q) = ((k + 1) % 3, (k + 2) % 3);
                    d[a][k] = 0.125 * c[k] * f[p] * f[q] * (s + f[k]);
                }
            }
            Some(z) => {
                let (p, q) = ((z + 1) % 3, (z + 2) % 3);
                let g = 1.0 - x[z] * x[z];
                let fp = 1.0 + x[p] * c[p];
                let fq = 1.0 + x[q] * c[q];
                n[a] = 0.25 * g * fp * fq;
                d[a][z] = 0.25 * (-2.0 * x[z]) * fp * fq;
                d[a][p] = 0.25 * g * c[p] * fq;
                d[a][q] = 0.25 * g * fp * c[q];
            }
        }
    }
    (n, d)
}

/// Adds wBᵀDB for one integration point given physical shape-function gradients.
fn add_btdb(k: &mut [f64], grads: &[[f64; 3]], lambda: f64, mu: f64, w: f64) {
    let nd = 3 * grads.len();
    for (a, ga) in grads.iter().enumerate() {
        for (b, gb) in grads.iter().enumerate() {
            // 3×3 block: λ ∇a ∇bᵀ + μ (∇a·∇b I + ∇b ∇aᵀ)
            let dot = ga[0] * gb[0] + ga[1] * gb[1] + ga[2] * gb[2];
            for i in 0..3 {
                for j in 0..3 {
                    let mut v = lambda * ga[i] * gb[j] + mu * ga[j] * gb[i];
                    if i == j {
                        v += mu * dot;
                    }
                    k[(3 * a + i) * nd + 3 * b + j] += w * v;
                }
            }
        }
    }
}

/// Adds w·ρ NᵀN (the same scalar block on each displacement direction).
fn add_ntn(m: &mut [f64], n: &[f64], rho: f64, w: f64) {
    let nd = 3 * n.len();
    for (a, na) in n.iter().enumerate() {
        for (b, nb) in n.iter().enumerate() {
            let v = w * rho * na * nb;
            for i in 0..3 {
                m[(3 * a + i) * nd + 3 * b + i] += v;
            }
        }
    }
}

/// Stiffness and consistent mass of an axis-aligned brick with edge lengths `h`.
pub fn hex20_matrices(h: [f64; 3], mat: &Material) -> (Vec<f64>, Vec<f64>) {
    let (lambda, mu) = mat.lame();
    let gp = [-(0.6f64).sqrt(), 0.0, (0.6f64).sqrt()];
    let gw = [5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0];
    let det = h[0] * h[1] * h[2] / 8.0;
    let mut k = vec![0.0; 3600];
    let mut m = vec![0.0; 3600];
    for (i, &xi) in gp.iter().enumerate() {
        for (j, &eta) in gp.iter().enumerate() {
            for (l, &zeta) in gp.iter().enumerate() {
                let w = gw[i] * gw[j] * gw[l] * det;
                let (n, d) = hex20_shape([xi, eta, zeta]);
                let grads: Vec<[f64; 3]> = d.iter().map(|g| [g[0] * 2.0 / h[0], g[1] * 2.0 / h[1], g[2] * 2.0 / h[2]]).collect();
                add_btdb(&mut k, &grads, lambda, mu, w);
                add_ntn(&mut m, &n, mat.rho, w);
            }
        }
    }
    symmetrize(&mut k, 60);
    symmetrize(&mut m, 60);
    (k, m)
}

/// Makes a row-major n × n matrix exactly symmetric (integration rounds both halves apart).
fn symmetrize(a: &mut [f64], n: usize) {
    for i in 0..n {
        for j in 0..i {
            let v = 0.5 * (a[i * n + j] + a[j * n + i]);
            a[i * n + j] = v;
            a[j * n + i] = v;
        }
    }
}

/// Edges of the 10-node tetrahedron: node 4 + e is the midpoint of `TET10_EDGES[e]`.
pub const TET10_EDGES: [[usize; 2]; 6] = [[0, 1], [1, 2], [0, 2], [0, 3], [1, 3], [2, 3]];

/// A polynomial in the barycentric coordinates L₁..L₄: (coefficient, exponents) terms.
type BaryPoly = Vec<(f64, [u8; 4])>;

/// Shape functions: corners Lᵢ(2Lᵢ − 1), midsides 4LᵢLⱼ.
fn tet10_shape_polys() -> Vec<BaryPoly> {
    let mut out = Vec::with_capacity(10);
    for i in 0..4 {
        let mut sq = [0u8; 4];
        sq[i] = 2;
        let mut lin = [0u8; 4];
        lin[i] = 1;
        out.push(vec![(2.0, sq), (-1.0, lin)]);
    }
    for [i, j] in TET10_EDGES {
        let mut e = [0u8; 4];
        e[i] = 1;
        e[j] = 1;
        out.push(vec![(4.0, e)]);
    }
    out
}

/// ∂N/∂Lₖ of each shape function, as barycentric polynomials.
fn tet10_shape_dpolys() -> Vec<[BaryPoly; 4]> {
    tet10_shape_polys()
        .into_iter()
        .map(|p| {
            std::array::from_fn(|k| {
                p.iter()
                    .filter(|(_, e)| e[k] > 0)
                    .map(|(c, e)| {
                        let mut e2 = *e;
                        e2[k] -= 1;
                        (c * e[k] as f64, e2)
                    })
                    .collect()
            })
        })
        .collect()
}

fn factorial(n: u32) -> f64 {
    (1..=n).map(|v| v as f64).product()
}

/// (1/V)∫ over the tetrahedron of the product of two barycentric polynomials.
fn bary_integral(p: &BaryPoly, q: &BaryPoly) -> f64 {
    let mut s = 0.0;
    for (a, ea) in p {
        for (b, eb) in q {
            let e: [u32; 4] = std::array::from_fn(|k| (ea[k] + eb[k]) as u32);
            let num: f64 = e.iter().map(|&v| factorial(v)).product();
            s += a * b * 6.0 * num / factorial(e.iter().sum::<u32>() + 3);
        }
    }
    s
}

/// Stiffness and consistent mass of a straight-sided 10-node tetrahedron with corner
/// coordinates `x` (positive orientation not required).
pub fn tet10_matrices(x: [[f64; 3]; 4], mat: &Material) -> (Vec<f64>, Vec<f64>) {
    let (lambda, mu) = mat.lame();
    // ∇Lₖ: rows of the inverse of [x₁−x₀, x₂−x₀, x₃−x₀]ᵀ, ∇L₀ = −Σ
    let j = [
        [x[1][0] - x[0][0], x[1][1] - x[0][1], x[1][2] - x[0][2]],
        [x[2][0] - x[0][0], x[2][1] - x[0][1], x[2][2] - x[0][2]],
        [x[3][0] - x[0][0], x[3][1] - x[0][1], x[3][2] - x[0][2]],
    ];
    let det = j[0][0] * (j[1][1] * j[2][2] - j[1][2] * j[2][1]) - j[0][1] * (j[1][0] * j[2][2] - j[1][2] * j[2][0])
        + j[0][2] * (j[1][0] * j[2][1] - j[1][1] * j[2][0]);
    let vol = det.abs() / 6.0;
    // inverse of J (columns are ∇L₁, ∇L₂, ∇L₃)
    let inv = [
        [
            (j[1][1] * j[2][2] - j[1][2] * j[2][1]) / det,
            (j[0][2] * j[2][1] - j[0][1] * j[2][2]) / det,
            (j[0][1] * j[1][2] - j[0][2] * j[1][1]) / det,
        ],
        [
            (j[1][2] * j[2][0] - j[1][0] * j[2][2]) / det,
            (j[0][0] * j[2][2] - j[0][2] * j[2][0]) / det,
            (j[0][2] * j[1][0] - j[0][0] * j[1][2]) / det,
        ],
        [
            (j[1][0] * j[2][1] - j[1][1] * j[2][0]) / det,
            (j[0][1] * j[2][0] - j[0][0] * j[2][1]) / det,
            (j[0][0] * j[1][1] - j[0][1] * j[1][0]) / det,
        ],
    ];
    let mut gl = [[0.0; 3]; 4];
    for k in 0..3 {
        for d in 0..3 {
            gl[k + 1][d] = inv[d][k];
        }
    }
    for d in 0..3 {
        gl[0][d] = -(gl[1][d] + gl[2][d] + gl[3][d]);
    }
    let shapes = tet10_shape_polys();
    let dshapes = tet10_shape_dpolys();
    // physical gradient of Nₐ in direction d: Σₖ ∂Nₐ/∂Lₖ ∇Lₖ[d], a barycentric polynomial
    let grads: Vec<[BaryPoly; 3]> = dshapes
        .iter()
        .map(|dp| std::array::from_fn(|d| (0..4).flat_map(|k| dp[k].iter().map(move |(c, e)| (c * gl[k][d], *e))).collect()))
        .collect();
    let mut k = vec![0.0; 900];
    let mut m = vec![0.0; 900];
    for a in 0..10 {
        for b in 0..10 {
            let mut g = [[0.0; 3]; 3]; // g[i][j] = ∫ ∂ᵢNₐ ∂ⱼN_b
            for (i, gi) in g.iter_mut().enumerate() {
                for (jj, v) in gi.iter_mut().enumerate() {
                    *v = vol * bary_integral(&grads[a][i], &grads[b][jj]);
                }
            }
            let dot = g[0][0] + g[1][1] + g[2][2];
            for i in 0..3 {
                for jj in 0..3 {
                    let mut v = lambda * g[i][jj] + mu * g[jj][i];
                    if i == jj {
                        v += mu * dot;
                    }
                    k[(3 * a + i) * 30 + 3 * b + jj] = v;
                }
            }
            let mv = mat.rho * vol * bary_integral(&shapes[a], &shapes[b]);
            for i in 0..3 {
                m[(3 * a + i) * 30 + 3 * b + i] = mv;
            }
        }
    }
    symmetrize(&mut k, 30);
    symmetrize(&mut m, 30);
    (k, m)
}

#[cfg(test)]
mod tests {
    use super::*;

    const STEEL: Material = Material { e: 210e9, nu: 0.3, rho: 7850.0 };

    fn rigid_modes(x: &[[f64; 3]]) -> Vec<Vec<f64>> {
        let mut out = vec![];
        for d in 0..3 {
            let mut v = vec![0.0; 3 * x.len()];
            for a in 0..x.len() {
                v[3 * a + d] = 1.0;
            }
            out.push(v);
        }
        for (p, q) in [(1usize, 2usize), (2, 0), (0, 1)] {
            let mut v = vec![0.0; 3 * x.len()];
            for (a, xa) in x.iter().enumerate() {
                v[3 * a + p] = -xa[q];
                v[3 * a + q] = xa[p];
            }
            out.push(v);
        }
        out
    }

    fn apply(k: &[f64], v: &[f64]) -> Vec<f64> {
        let n = v.len();
        (0..n).map(|i| (0..n).map(|j| k[i * n + j] * v[j]).sum()).collect()
    }

    fn check_element(k: &[f64], m: &[f64], x: &[[f64; 3]], vol: f64) {
        let n = 3 * x.len();
        let kmax = k.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        for i in 0..n {
            for j in 0..n {
                assert!((k[i * n + j] - k[j * n + i]).abs() <= 1e-12 * kmax);
            }
        }
        for rb in rigid_modes(x) {
            let f = apply(k, &rb);
            let scale = kmax * rb.iter().fold(0.0f64, |a, b| a.max(b.abs()));
            assert!(f.iter().all(|v| v.abs() <= 1e-10 * scale), "rigid-body mode has energy");
        }
        // mass of the x translation: ρV
        let ones: Vec<f64> = (0..n).map(|i| if i % 3 == 0 { 1.0 } else { 0.0 }).collect();
        let total: f64 = apply(m, &ones).iter().zip(&ones).map(|(a, b)| a * b).sum();
        assert!((total - STEEL.rho * vol).abs() <= 1e-12 * STEEL.rho * vol);
        // constant strain: u = ε x gives σ = Dε, the strain energy is V·½εᵀDε
        let eps_xx = 1e-3;
        let u: Vec<f64> = x.iter().flat_map(|p| [eps_xx * p[0], 0.0, 0.0]).collect();
        let e2: f64 = apply(k, &u).iter().zip(&u).map(|(a, b)| a * b).sum();
        let (lambda, mu) = STEEL.lame();
        let exact = vol * (lambda + 2.0 * mu) * eps_xx * eps_xx;
        assert!((e2 - exact).abs() <= 1e-10 * exact, "constant-strain energy {e2} vs {exact}");
    }

    #[test]
    fn hex20_properties() {
        let h = [0.2, 0.1, 0.05];
        let (k, m) = hex20_matrices(h, &STEEL);
        let x: Vec<[f64; 3]> =
            HEX20_NODES.iter().map(|c| [0.5 * h[0] * c[0] as f64, 0.5 * h[1] * c[1] as f64, 0.5 * h[2] * c[2] as f64]).collect();
        check_element(&k, &m, &x, h[0] * h[1] * h[2]);
    }

    #[test]
    fn tet10_properties() {
        let c = [[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.05, 0.2, 0.0], [0.1, 0.05, 0.25]];
        let (k, m) = tet10_matrices(c, &STEEL);
        let mut x = c.to_vec();
        for [i, j] in TET10_EDGES {
            x.push([(c[i][0] + c[j][0]) / 2.0, (c[i][1] + c[j][1]) / 2.0, (c[i][2] + c[j][2]) / 2.0]);
        }
        check_element(&k, &m, &x, 0.3 * 0.2 * 0.25 / 6.0);
    }
}
