use super::prelude::*;

/// No variable (a held or unoriented node), in a [`Term`].
pub(super) const NO_VAR: u32 = u32::MAX;

/// One residual term of a refinement with what its block needs: the ranks of its nodes (see
/// `refine`), their variables ([`NO_VAR`] where held) and the measurement.
#[derive(Clone, Copy)]
pub(super) enum Term {
    Range {
        a: u32,
        b: u32,
        xa: u32,
        xb: u32,
        range: f64,
        std: f64,
        one_sided: Option<f64>,
    },
    /// `u_level`: the body-frame direction levelled by the observer's roll and pitch
    Angle {
        i: u32,
        j: u32,
        xi: u32,
        xj: u32,
        yi: u32,
        u_level: Vec3,
        range: f64,
        std_rad: f64,
        delta: f64,
    },
    /// A soft anchor's surveyed position, `(xᵢ − target)/σ`.
    Prior {
        i: u32,
        xi: u32,
        target: Vec3,
        std: f64,
    },
}

impl Term {
    /// The whitened residual block at positions `x` and yaws `yaw` (both in rank order).
    pub(super) fn block(&self, x: &[Vec3], yaw: &[f64], range_delta: f64, angle_scale: f64) -> Block {
        let mut cols = Cols::new();
        // a node's three position columns, each scaled by `c(k)`
        let mut position = |v: u32, c: &dyn Fn(usize) -> [f64; 3]| {
            if v != NO_VAR {
                for k in 0..3 {
                    cols.push((v as usize + k, c(k)));
                }
            }
        };
        match *self {
            Term::Range { a, b, xa, xb, range, std, one_sided } => {
                let d = x[b as usize] - x[a as usize];
                let dn = d.norm().max(1e-9);
                let u = d / (dn * std);
                position(xb, &|k| [u[k], 0.0, 0.0]);
                position(xa, &|k| [-u[k], 0.0, 0.0]);
                Block { rows: 1, e: [(dn - range) / std, 0.0, 0.0], one_sided, delta: range_delta, angle: false, cols }
            }
            Term::Angle { i, j, xi, xj, yi, u_level, range, std_rad, delta } => {
                let s = angle_scale / (range * std_rad).max(1e-3);
                let d = x[j as usize] - x[i as usize];
                let m = range * (rot_z(yaw[i as usize]) * u_level);
                let e = (d - m) * s;
                let unit = |k: usize, sign: f64| {
                    let mut c = [0.0; 3];
                    c[k] = sign * s;
                    c
                };
                position(xj, &|k| unit(k, 1.0));
                position(xi, &|k| unit(k, -1.0));
                if yi != NO_VAR {
                    // ∂(−m)/∂ψ = −ẑ × m
                    cols.push((yi as usize, [m.y * s, -m.x * s, 0.0]));
                }
                Block { rows: 3, e: [e.x, e.y, e.z], one_sided: None, delta, angle: true, cols }
            }
            Term::Prior { i, xi, target, std } => {
                let e = (x[i as usize] - target) / std;
                position(xi, &|k| {
                    let mut c = [0.0; 3];
                    c[k] = 1.0 / std;
                    c
                });
                Block { rows: 3, e: [e.x, e.y, e.z], one_sided: None, delta: range_delta, angle: false, cols }
            }
        }
    }
}

/// Per node, its place along a Z-order (Morton) curve of its horizontal position in the
/// bounding box of the placed nodes (unplaced nodes last).
pub(super) fn z_order_keys(x: &[Option<Vec3>]) -> Vec<u64> {
    let (mut lo, mut hi) = (Vec3::repeat(f64::INFINITY), Vec3::repeat(f64::NEG_INFINITY));
    for p in x.iter().flatten() {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let span = (hi - lo).xy().max().max(1e-9);
    // spreads the 16 bits of v over the even bits of a u32
    let spread = |v: u32| {
        let mut v = v & 0xffff;
        v = (v | (v << 8)) & 0x00ff_00ff;
        v = (v | (v << 4)) & 0x0f0f_0f0f;
        v = (v | (v << 2)) & 0x3333_3333;
        (v | (v << 1)) & 0x5555_5555
    };
    x.iter()
        .map(|p| match p {
            Some(p) => {
                let q = |c: f64| (((c / span).clamp(0.0, 1.0)) * 65535.0) as u32;
                let d = p - lo;
                u64::from(spread(q(d.x)) | (spread(q(d.y)) << 1))
            }
            None => u64::MAX,
        })
        .collect()
}

/// One residual block: weight, residual vector (1 or 3 rows), and per variable its column(s).
pub(super) struct Block {
    pub(super) rows: usize,
    pub(super) e: [f64; 3],
    /// A range's one-sided NLOS threshold ([`crate::model::robust::RobustKernel::range`]).
    pub(super) one_sided: Option<f64>,
    /// The robust kernel's threshold (σ): `robust_delta` for ranges and priors, [`Obs::delta`]
    /// for bearings.
    pub(super) delta: f64,
    /// A bearing's block (the angle kernel), else a range's or a prior's (the ranges' kernel).
    pub(super) angle: bool,
    /// (variable index, column over the rows)
    pub(super) cols: Cols,
}

/// A residual block's columns, stored inline: a block touches at most two nodes' positions and
/// one yaw (7 columns), and half a million heap allocations per evaluation — scattered over the
/// heap, so that the assembly chased a pointer per block — cost more than the arithmetic.
#[derive(Clone, Copy)]
pub(super) struct Cols {
    pub(super) len: usize,
    pub(super) items: [(usize, [f64; 3]); 7],
}

impl Cols {
    pub(super) fn new() -> Self {
        Self { len: 0, items: [(0, [0.0; 3]); 7] }
    }

    pub(super) fn push(&mut self, c: (usize, [f64; 3])) {
        self.items[self.len] = c;
        self.len += 1;
    }
}

impl std::ops::Deref for Cols {
    type Target = [(usize, [f64; 3])];

    fn deref(&self) -> &Self::Target {
        &self.items[..self.len]
    }
}
