//! Observation and action spaces (gymnasium's `Box` and `Discrete`).
use std::fmt;

/// A box in R^n: the shape is `low.len()`; bounds are inclusive and may be infinite.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxSpace {
    /// Lower bounds, one per dimension.
    pub low: Vec<f32>,
    /// Upper bounds, one per dimension.
    pub high: Vec<f32>,
}

impl BoxSpace {
    /// A box with the given bounds.
    ///
    /// # Panics
    /// If `low` and `high` differ in length or some `low[i] > high[i]`.
    pub fn new(low: Vec<f32>, high: Vec<f32>) -> Self {
        assert_eq!(low.len(), high.len(), "BoxSpace bounds differ in length");
        assert!(
            low.iter().zip(&high).all(|(l, h)| l <= h),
            "BoxSpace has low > high"
        );
        Self { low, high }
    }
    /// The same bounds `[lo, hi]` in every one of `dim` dimensions.
    pub fn uniform(dim: usize, lo: f32, hi: f32) -> Self {
        Self::new(vec![lo; dim], vec![hi; dim])
    }
    /// Number of dimensions.
    pub fn dim(&self) -> usize {
        self.low.len()
    }
    /// Whether `x` has the right length, is finite, and lies inside the bounds.
    pub fn contains(&self, x: &[f32]) -> bool {
        x.len() == self.dim()
            && x.iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(v, (l, h))| v.is_finite() && v >= l && v <= h)
    }
    /// Clamps `x` into the box, element-wise.
    pub fn clip(&self, x: &mut [f32]) {
        for (v, (l, h)) in x.iter_mut().zip(self.low.iter().zip(&self.high)) {
            *v = v.clamp(*l, *h);
        }
    }
    /// A uniform sample (finite bounds only; infinite ones are sampled in [-1, 1]).
    pub fn sample(&self, rng: &mut impl rand::Rng) -> Vec<f32> {
        self.low
            .iter()
            .zip(&self.high)
            .map(|(&l, &h)| {
                let (l, h) = if l.is_finite() && h.is_finite() {
                    (l, h)
                } else {
                    (l.max(-1.0), h.min(1.0))
                };
                if l == h {
                    l
                } else {
                    rng.random_range(l..=h)
                }
            })
            .collect()
    }
}

/// `n` discrete actions `0..n`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DiscreteSpace {
    /// Number of choices.
    pub n: usize,
}

/// Either kind of space.
#[derive(Clone, Debug, PartialEq)]
pub enum Space {
    /// Continuous box.
    Box(BoxSpace),
    /// Discrete choice, encoded as one `f32` holding the index.
    Discrete(DiscreteSpace),
}

impl Space {
    /// Whether `x` is a member of the space.
    pub fn contains(&self, x: &[f32]) -> bool {
        match self {
            Space::Box(b) => b.contains(x),
            Space::Discrete(d) => {
                x.len() == 1 && x[0].fract() == 0.0 && x[0] >= 0.0 && (x[0] as usize) < d.n
            }
        }
    }
    /// Flat dimension of a member (1 for discrete).
    pub fn dim(&self) -> usize {
        match self {
            Space::Box(b) => b.dim(),
            Space::Discrete(_) => 1,
        }
    }
    /// A uniform sample.
    pub fn sample(&self, rng: &mut impl rand::Rng) -> Vec<f32> {
        match self {
            Space::Box(b) => b.sample(rng),
            Space::Discrete(d) => vec![rng.random_range(0..d.n) as f32],
        }
    }
    /// The box, if this is one.
    pub fn as_box(&self) -> Option<&BoxSpace> {
        match self {
            Space::Box(b) => Some(b),
            Space::Discrete(_) => None,
        }
    }
}

impl fmt::Display for Space {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Space::Box(b) => write!(f, "Box(low={:?}, high={:?})", b.low, b.high),
            Space::Discrete(d) => write!(f, "Discrete({})", d.n),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_contains_checks_shape_bounds_and_finiteness() {
        let b = Space::Box(BoxSpace::new(vec![-1.0, 0.0], vec![1.0, 2.0]));
        assert!(b.contains(&[0.0, 2.0]));
        assert!(!b.contains(&[0.0, 2.1]));
        assert!(!b.contains(&[0.0]));
        assert!(!b.contains(&[f32::NAN, 1.0]));
    }

    #[test]
    fn discrete_contains_only_integer_indices_below_n() {
        let d = Space::Discrete(DiscreteSpace { n: 3 });
        assert!(d.contains(&[2.0]));
        assert!(!d.contains(&[3.0]));
        assert!(!d.contains(&[0.5]));
        assert!(!d.contains(&[-1.0]));
    }
}
