//! The action space: dimensions with a range and a number of levels, codes, the search
//! tree's nodes, and the schedule that orders the dimensions' comparisons.
//!
//! A dimension with n levels has codes 0 … n − 1 (n = 2 to 65,536: with n = ARR + 1 a code
//! is a timer's compare value itself). Its search tree splits the codes of a node in two
//! halves, the left one the smaller when they differ, so the leaves lie at two depths,
//! ⌊log2 n⌋ and ⌈log2 n⌉ (thesis 5.3: "some leaves will not be at the bottom level"), and a
//! decision makes ⌈log2 n⌉ comparisons. For n = 2^N this is the thesis's tree (figure 5.3):
//! the left/right choices are the bits of the code, most significant first.
//!
//! A node's search point is kept in *half-codes*, an integer: the node holding codes
//! lo … hi sits at h = lo + hi, the middle of its two extreme codes, and the leaf of code k
//! at h = 2k. So the search never rounds: a leaf lands exactly on
//! `min + k (max − min) / (n − 1)`.
//!
//! **Constant time.** A leaf reached above the bottom level stays where it is: both its
//! "children" are the leaf itself, so the remaining comparisons of its dimension compare a
//! node with itself and change nothing. The choice is a mask select ([`Node::choose`]), not
//! a branch, so every state executes the same instructions.
use heapless::Vec;
use serde::{Deserialize, Serialize};

pub use crate::spacing::{point_value, spaced_value, Spacing};

/// Fewest levels of one dimension.
pub const MIN_LEVELS: u32 = 2;
/// Most levels of one dimension (codes up to 65,535, a `u16`).
pub const MAX_LEVELS: u32 = 1 << 16;
/// Most comparisons one dimension takes, ⌈log2 MAX_LEVELS⌉.
pub const MAX_DEPTH: u32 = 16;

/// One control variable: physical range, number of levels and their spacing.
///
/// ```
/// use bas_embedded::action::{Dimension, Spacing};
/// let force = Dimension::even(-50.0, 50.0, 256);
/// assert_eq!((force.depth(), force.max_code()), (8, 255));
/// assert_eq!((force.value(0), force.value(255)), (Some(-50.0), Some(50.0)));
/// let timer = Dimension::even(0.0, 1.0, 3600);
/// assert_eq!(timer.depth(), 12);
/// let fine = Dimension { spacing: Spacing::Cubic, ..force };
/// assert!(fine.value(128).unwrap() - fine.value(127).unwrap() < 0.2);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dimension {
    /// Value of code 0.
    pub min: f32,
    /// Value of the largest code.
    pub max: f32,
    /// Number of codes, [`MIN_LEVELS`] to [`MAX_LEVELS`].
    pub levels: u32,
    /// How the values lie between `min` and `max`.
    pub spacing: Spacing,
}

impl Dimension {
    /// `levels` evenly spaced values from `min` to `max`.
    pub const fn even(min: f32, max: f32, levels: u32) -> Dimension {
        Dimension {
            min,
            max,
            levels,
            spacing: Spacing::Even,
        }
    }
    /// Largest code, `levels - 1`.
    pub fn max_code(&self) -> u16 {
        (self.levels.wrapping_sub(1) & 0xFFFF) as u16
    }
    /// Half-code of the root's search point, the middle of the range, where the search
    /// starts.
    pub fn middle(&self) -> u32 {
        Node::root(self).point()
    }
    /// Comparisons this dimension takes in a decision, ⌈log2 levels⌉ (a loop of at most
    /// [`MAX_DEPTH`] steps: ARMv6-M has no count-leading-zeros instruction).
    pub fn depth(&self) -> u32 {
        let mut d = 0u32;
        while d < MAX_DEPTH && (1u32 << d) < self.levels {
            d = d.wrapping_add(1);
        }
        d
    }
    /// Physical value of a code, for a computed spacing (listed values are in the blob:
    /// [`Controller::action_value`](crate::Controller::action_value) reads any spacing).
    pub fn value(&self, code: u16) -> Option<f64> {
        self.value_at(u32::from(code).wrapping_mul(2))
    }
    /// Physical value of a search point in half-codes, for a computed spacing.
    pub fn value_at(&self, h: u32) -> Option<f64> {
        spaced_value(
            self.spacing,
            f64::from(self.min),
            f64::from(self.max),
            self.max_code(),
            h,
        )
    }
    /// The nearest code to a physical value (clamped to the range; NaN gives code 0), for
    /// an evenly spaced dimension (the place, for another spacing).
    pub fn nearest_code(&self, value: f64) -> u16 {
        let span = f64::from(self.max) - f64::from(self.min);
        let k = (value - f64::from(self.min)) / span * f64::from(self.max_code());
        if k.is_nan() {
            0
        } else {
            let r = libm::round(k).clamp(0.0, f64::from(self.max_code()));
            r as u16
        }
    }
}

/// A node of one dimension's search tree: the codes `lo … lo + size − 1`.
///
/// ```
/// use bas_embedded::action::{Dimension, Node};
/// // Three levels: the root holds 0..=2 (point 1.0), its left child code 0, its right
/// // child 1..=2 (point 1.5, between codes 1 and 2).
/// let d = Dimension::even(0.0, 2.0, 3);
/// let root = Node::root(&d);
/// let (l, r) = root.children();
/// let v = |n: Node| d.value_at(n.point()).unwrap();
/// assert_eq!((v(root), v(l), v(r)), (1.0, 0.0, 1.5));
/// // A leaf's children are the leaf itself: a comparison below it changes nothing.
/// assert_eq!(l.children(), (l, l));
/// assert_eq!(root.choose(u32::MAX), l);
/// assert_eq!(root.choose(0).choose(0).code(), 2);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Node {
    lo: u32,
    size: u32,
}

impl Node {
    /// The root: every code of `dim`.
    pub fn root(dim: &Dimension) -> Node {
        Node {
            lo: 0,
            size: dim.levels,
        }
    }
    /// The search point in half-codes, `lo + hi`.
    #[inline(always)]
    pub fn point(self) -> u32 {
        self.lo
            .wrapping_mul(2)
            .wrapping_add(self.size)
            .wrapping_sub(1)
    }
    /// The lowest code under the node (the code, at a leaf).
    #[inline(always)]
    pub fn code(self) -> u16 {
        (self.lo & 0xFFFF) as u16
    }
    /// Whether the node holds one code.
    pub fn is_leaf(self) -> bool {
        self.size <= 1
    }
    /// The two children, the left holding the lower ⌊size/2⌋ codes, the right the rest; a
    /// leaf's children are itself. Branch-free.
    #[inline(always)]
    pub fn children(self) -> (Node, Node) {
        let half = self.size >> 1;
        // A leaf (half = 0) keeps its one code on the left too: half | 1 exactly then.
        let left = half | (half.wrapping_sub(1) >> 31);
        (
            Node {
                lo: self.lo,
                size: left,
            },
            Node {
                lo: self.lo.wrapping_add(half),
                size: self.size.wrapping_sub(half),
            },
        )
    }
    /// The left child where `left_mask` is all ones, the right where it is zero (the
    /// search's choice, without a branch).
    #[inline(always)]
    pub fn choose(self, left_mask: u32) -> Node {
        let (l, r) = self.children();
        Node {
            lo: r.lo ^ ((l.lo ^ r.lo) & left_mask),
            size: r.size ^ ((l.size ^ r.size) & left_mask),
        }
    }
}

/// The order in which a decision searches the dimensions (thesis 5.5, footnote 3: any
/// fixed order serves, but training and acting must use the same one).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Schedule {
    /// Every level of dimension 0, then every level of dimension 1, and so on.
    #[default]
    Sequential,
    /// One level of each dimension in turn (dimensions with fewer levels drop out when
    /// theirs are done).
    Interleaved,
}

impl Schedule {
    /// Every schedule.
    pub const ALL: [Schedule; 2] = [Schedule::Sequential, Schedule::Interleaved];

    /// The schedule's name on a command line and in a spec: `sequential`, `interleaved`.
    pub fn name(self) -> &'static str {
        match self {
            Schedule::Sequential => "sequential",
            Schedule::Interleaved => "interleaved",
        }
    }
}

impl core::str::FromStr for Schedule {
    type Err = &'static str;
    /// A [`name`](Schedule::name).
    ///
    /// ```
    /// use bas_embedded::action::Schedule;
    /// assert_eq!("interleaved".parse(), Ok(Schedule::Interleaved));
    /// assert!("zigzag".parse::<Schedule>().is_err());
    /// ```
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Schedule::ALL
            .into_iter()
            .find(|x| x.name() == s)
            .ok_or("expected `sequential` or `interleaved`")
    }
}

/// The joint action space: dimensions and the schedule of their comparisons.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionSpace<const D: usize> {
    /// The dimensions, in code order.
    pub dims: Vec<Dimension, D>,
    /// The order of their comparisons.
    pub schedule: Schedule,
}

impl<const D: usize> ActionSpace<D> {
    /// Total comparisons per decision, the sum of the dimensions' depths.
    pub fn comparisons(&self) -> u32 {
        self.dims.iter().map(|d| d.depth()).sum()
    }
    /// The comparisons of a decision in schedule order: (dimension, level within it,
    /// 1-based). The order depends on the action space only, never on a state.
    ///
    /// ```
    /// use bas_embedded::action::{ActionSpace, Dimension, Schedule};
    /// let d = |levels| Dimension::even(-1.0, 1.0, levels);
    /// let dims = [d(4), d(8)].into_iter().collect();
    /// let mut space = ActionSpace::<2> { dims, schedule: Schedule::Sequential };
    /// let order: Vec<_> = space.steps().collect();
    /// assert_eq!(order, [(0, 1), (0, 2), (1, 1), (1, 2), (1, 3)]);
    /// space.schedule = Schedule::Interleaved;
    /// let order: Vec<_> = space.steps().collect();
    /// assert_eq!(order, [(0, 1), (1, 1), (0, 2), (1, 2), (1, 3)]);
    /// ```
    pub fn steps(&self) -> Steps<D> {
        let mut depth = [0u32; D];
        let mut rounds = 0u32;
        for (x, d) in depth.iter_mut().zip(&self.dims) {
            *x = d.depth();
            rounds = rounds.max(*x);
        }
        let dims = self.dims.len().min(D) as u32;
        let interleaved = self.schedule == Schedule::Interleaved;
        Steps {
            depth,
            interleaved,
            outer_count: if interleaved { rounds } else { dims },
            inner_count: if interleaved { dims } else { rounds },
            outer: 0,
            inner: 0,
        }
    }
}

/// The comparisons of a decision in schedule order ([`ActionSpace::steps`]): a cursor over
/// (dimension, level) pairs, dimensions outside and levels inside (sequential) or the other
/// way round (interleaved), that skips the levels a dimension does not have.
#[derive(Clone, Debug)]
pub struct Steps<const D: usize> {
    depth: [u32; D],
    interleaved: bool,
    outer_count: u32,
    inner_count: u32,
    outer: u32,
    inner: u32,
}

impl<const D: usize> Iterator for Steps<D> {
    type Item = (usize, u32);
    fn next(&mut self) -> Option<(usize, u32)> {
        while self.outer < self.outer_count {
            let (j, level) = if self.interleaved {
                (self.inner, self.outer)
            } else {
                (self.outer, self.inner)
            };
            self.inner = self.inner.wrapping_add(1);
            if self.inner >= self.inner_count {
                self.inner = 0;
                self.outer = self.outer.wrapping_add(1);
            }
            if level < self.depth.get(j as usize).copied().unwrap_or(0) {
                return Some((j as usize, level.wrapping_add(1)));
            }
        }
        None
    }
}

/// A decided action: one code per dimension (what a PWM compare register takes).
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Action<const D: usize> {
    /// Codes in the action space's dimension order.
    pub codes: Vec<u16, D>,
}

/// The path from the root to the leaf of `code`: after each choice, the search point
/// (half-codes) and the choice (true = right, increase). Its length is the leaf's depth,
/// ⌊log2 levels⌋ or ⌈log2 levels⌉; for 2^N levels the choices are the bits of the code,
/// most significant first. `code` beyond the largest code is taken as the largest.
///
/// ```
/// use bas_embedded::action::{path_to_code, Dimension};
/// // Appendix A: 8 levels on [1, 8], choices -, -, + give 2.0 (code 1).
/// let d = Dimension::even(1.0, 8.0, 8);
/// let path: Vec<(u32, bool)> = path_to_code(&d, 1).collect();
/// let values: Vec<f64> = path.iter().map(|&(h, _)| d.value_at(h).unwrap()).collect();
/// assert_eq!(values, [2.5, 1.5, 2.0]);
/// assert_eq!(path.iter().map(|p| p.1).collect::<Vec<_>>(), [false, false, true]);
/// ```
pub fn path_to_code(dim: &Dimension, code: u16) -> impl Iterator<Item = (u32, bool)> + '_ {
    let code = u32::from(code.min(dim.max_code()));
    let mut node = Node::root(dim);
    core::iter::from_fn(move || {
        if node.is_leaf() {
            return None;
        }
        let (l, r) = node.children();
        let right = code >= r.lo;
        node = if right { r } else { l };
        Some((node.point(), right))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dim(levels: u32) -> Dimension {
        Dimension::even(-50.0, 50.0, levels)
    }

    /// Every code of every level count is reached by its path and by the masked search
    /// following the path's choices, at a leaf of depth ⌊log2 n⌋ or ⌈log2 n⌉, exactly.
    #[test]
    fn every_code_is_reached_and_exact() {
        let counts = (2..=300u32).chain([1000, 1024, 3600, 4096, 65_535, 65_536]);
        for n in counts {
            let d = dim(n);
            let depth = d.depth();
            assert_eq!(depth, 32 - (n - 1).leading_zeros(), "{n}");
            let max = f64::from(d.max_code());
            let step = if n > 5000 { 97 } else { 1 };
            for code in (0..n).step_by(step).map(|c| c as u16) {
                let path: std::vec::Vec<_> = path_to_code(&d, code).collect();
                assert!(path.len() as u32 == depth || path.len() as u32 + 1 == depth);
                let (h, _) = *path.last().unwrap();
                assert_eq!(h, 2 * u32::from(code), "{n} levels, code {code}");
                let want = -50.0 + f64::from(code) * 100.0 / max;
                assert!((d.value_at(h).unwrap() - want).abs() < 1e-9);
                assert_eq!(d.nearest_code(want), code);
                // The search: depth comparisons, the path's choices then anything.
                let mut node = Node::root(&d);
                for level in 0..depth as usize {
                    let right = path.get(level).map_or(level % 2 == 0, |p| p.1);
                    node = node.choose(if right { 0 } else { u32::MAX });
                }
                assert_eq!((node.code(), node.point()), (code, h));
            }
        }
    }

    /// For 2^N levels the tree is the thesis's: the choices are the code's bits, the
    /// search points `middle ± 2^(N-l)`.
    #[test]
    fn powers_of_two_are_the_thesis_tree() {
        for bits in 1..=MAX_DEPTH {
            let d = dim(1 << bits);
            assert_eq!(d.middle(), (1 << bits) - 1);
            for code in (0..(1u32 << bits)).step_by(1 + (1 << bits) / 300) {
                let mut h = d.middle();
                for (l, (p, right)) in path_to_code(&d, code as u16).enumerate() {
                    let step = 1u32 << (bits - 1 - l as u32);
                    let bit = (code >> (bits - 1 - l as u32)) & 1 == 1;
                    assert_eq!(right, bit);
                    h = if bit { h + step } else { h - step };
                    assert_eq!(p, h);
                }
            }
        }
    }

    #[test]
    fn four_levels_on_zero_to_three() {
        // algorithm note: N = 2 on [0, 3]: first level probes 1.5 ± 1, leaves 0, 1, 2, 3.
        let d = Dimension::even(0.0, 3.0, 4);
        assert_eq!(d.value_at(d.middle()), Some(1.5));
        let firsts: std::vec::Vec<f64> = (0..4)
            .map(|c| d.value_at(path_to_code(&d, c).next().unwrap().0).unwrap())
            .collect();
        assert_eq!(firsts, [0.5, 0.5, 2.5, 2.5]);
        let leaves: std::vec::Vec<f64> = (0..4)
            .map(|c| d.value_at(path_to_code(&d, c).last().unwrap().0).unwrap())
            .collect();
        assert_eq!(leaves, [0.0, 1.0, 2.0, 3.0]);
    }

    /// Five levels (a five-position actuator): leaves at depths 2 and 3.
    #[test]
    fn five_levels() {
        let d = dim(5);
        let depths: std::vec::Vec<usize> = (0..5).map(|c| path_to_code(&d, c).count()).collect();
        assert_eq!(depths, [2, 2, 2, 3, 3]);
        assert_eq!(d.depth(), 3);
    }

    /// Each schedule visits every level of every dimension once, in level order.
    #[test]
    fn schedules_visit_every_level_once() {
        for levels in [[2u32, 2, 2], [1000, 3, 256], [65_536, 5, 2], [7, 7, 7]] {
            let dims: Vec<Dimension, 3> = levels.iter().map(|&n| dim(n)).collect();
            for schedule in [Schedule::Sequential, Schedule::Interleaved] {
                let space = ActionSpace {
                    dims: dims.clone(),
                    schedule,
                };
                let steps: std::vec::Vec<_> = space.steps().collect();
                assert_eq!(steps.len() as u32, space.comparisons());
                for (j, d) in dims.iter().enumerate() {
                    let mine: std::vec::Vec<u32> =
                        steps.iter().filter(|s| s.0 == j).map(|s| s.1).collect();
                    assert_eq!(mine, (1..=d.depth()).collect::<std::vec::Vec<_>>());
                }
            }
        }
    }
}
