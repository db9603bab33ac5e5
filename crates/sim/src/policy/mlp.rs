//! Dense layers in plain f32 loops (the expert nets are tiny), with buffers allocated once at load.
use cassette_data::error::{Error, Result};
use std::path::Path;

/// y = W x + b, W row-major [out, inp].
#[derive(Debug, Clone)]
pub struct Linear {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
    pub inp: usize,
    pub out: usize,
}

impl Linear {
    /// Checks a [out, inp] weight against an [out] bias; `name` is the layer's name for errors.
    pub fn new(path: &Path, name: &str, w: (&[usize], &[f32]), b: (&[usize], &[f32])) -> Result<Linear> {
        let (&[out, inp], &[bout]) = (w.0, b.0) else {
            return Err(Error::invalid(
                path,
                name,
                format!("weight shape {:?} / bias shape {:?}, want [out, in] / [out]", w.0, b.0),
            ));
        };
        if bout != out || w.1.len() != out * inp || b.1.len() != out || inp == 0 || out == 0 {
            return Err(Error::invalid(
                path,
                name,
                format!("weight shape {:?} does not match bias shape {:?}", w.0, b.0),
            ));
        }
        Ok(Linear { w: w.1.to_vec(), b: b.1.to_vec(), inp, out })
    }

    pub fn forward(&self, x: &[f32], y: &mut [f32]) {
        for (o, yo) in y[..self.out].iter_mut().enumerate() {
            let row = &self.w[o * self.inp..(o + 1) * self.inp];
            *yo = self.b[o] + dot(row, &x[..self.inp]);
        }
    }
}

pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    // Four partial sums: fewer dependent adds, and closer to a pairwise sum than one running total.
    let mut s = [0f32; 4];
    let (ac, bc) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f32 = ac.remainder().iter().zip(bc.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ac.zip(bc) {
        for k in 0..4 {
            s[k] += x[k] * y[k];
        }
    }
    (s[0] + s[1]) + (s[2] + s[3]) + tail
}

/// Linear layers with ReLU between them and none after the last.
#[derive(Debug, Clone)]
pub struct Mlp {
    pub layers: Vec<Linear>,
    a: Vec<f32>,
    b: Vec<f32>,
}

impl Mlp {
    pub fn new(path: &Path, layers: Vec<Linear>) -> Result<Mlp> {
        if layers.is_empty() {
            return Err(Error::invalid(path, "layers", "no layers"));
        }
        for (i, pair) in layers.windows(2).enumerate() {
            if pair[0].out != pair[1].inp {
                return Err(Error::invalid(
                    path,
                    format!("layer {}", i + 1),
                    format!("takes {} inputs but layer {i} gives {}", pair[1].inp, pair[0].out),
                ));
            }
        }
        let width = layers.iter().map(|l| l.out).max().unwrap_or(0);
        Ok(Mlp { layers, a: vec![0.0; width], b: vec![0.0; width] })
    }
    pub fn inp(&self) -> usize {
        self.layers[0].inp
    }
    pub fn out(&self) -> usize {
        self.layers[self.layers.len() - 1].out
    }
    /// Widths of every layer's output, the last being the action size.
    pub fn widths(&self) -> Vec<usize> {
        self.layers.iter().map(|l| l.out).collect()
    }

    pub fn forward(&mut self, x: &[f32], y: &mut [f32]) {
        let n = self.layers.len();
        let (mut cur, mut next) = (&mut self.a, &mut self.b);
        for (i, l) in self.layers.iter().enumerate() {
            let input: &[f32] = if i == 0 { x } else { &cur[..] };
            if i + 1 == n {
                l.forward(input, y);
            } else {
                l.forward(input, next);
                next[..l.out].iter_mut().for_each(|v| *v = v.max(0.0));
                std::mem::swap(&mut cur, &mut next);
            }
        }
    }
}

/// The start of every expert's `act`: the lengths checked against `info` and the observation
/// normalised into `x`.
///
/// # Panics
/// If `obs` or `action` has the wrong length (a caller bug, checked once at setup).
pub fn act_input(
    who: &str,
    info: &super::PolicyInfo,
    obs: &[f32],
    action: &[f32],
    mean: &[f32],
    std: &[f32],
    x: &mut [f32],
) {
    assert_eq!(obs.len(), info.obs_dim, "{who} policy: observation length");
    assert_eq!(action.len(), info.act_dim, "{who} policy: action length");
    normalize(obs, mean, std, x);
}

/// (x - mean) / std, elementwise.
pub fn normalize(x: &[f32], mean: &[f32], std: &[f32], out: &mut [f32]) {
    for (((o, x), m), s) in out.iter_mut().zip(x).zip(mean).zip(std) {
        *o = (x - m) / s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_layer_relu_by_hand() {
        let p = Path::new("t");
        let l0 = Linear::new(p, "0", (&[2, 2], &[1.0, -1.0, 2.0, 0.5]), (&[2], &[0.0, -10.0])).unwrap();
        let l1 = Linear::new(p, "1", (&[1, 2], &[3.0, 1.0]), (&[1], &[0.5])).unwrap();
        let mut m = Mlp::new(p, vec![l0, l1]).unwrap();
        let mut y = [0.0];
        // layer 0: [1*3 - 1*1, 2*3 + 0.5*1 - 10] = [2, -3.5] -> relu [2, 0]; layer 1: 3*2 + 0.5
        m.forward(&[3.0, 1.0], &mut y);
        assert_eq!(y, [6.5]);
        assert_eq!(dot(&[1.0, 2.0, 3.0, 4.0, 5.0], &[1.0; 5]), 15.0);
    }

    #[test]
    fn shape_mismatches_are_errors() {
        let p = Path::new("t");
        assert!(Linear::new(p, "0", (&[2, 2], &[0.0; 4]), (&[3], &[0.0; 3])).is_err());
        assert!(Linear::new(p, "0", (&[4], &[0.0; 4]), (&[4], &[0.0; 4])).is_err());
        let l0 = Linear::new(p, "0", (&[2, 2], &[0.0; 4]), (&[2], &[0.0; 2])).unwrap();
        let l1 = Linear::new(p, "1", (&[1, 3], &[0.0; 3]), (&[1], &[0.0])).unwrap();
        assert!(Mlp::new(p, vec![l0, l1]).unwrap_err().to_string().contains("takes 3 inputs"));
    }
}
