//! Divergence counters (issue 3): SIMD utilisation, node visits and triangle tests per ray, per
//! bounce, and where the device has VK_KHR_shader_clock the subgroup-clock ticks per ray, read
//! back from the buffer `glsl/divergence.glsl` writes when
//! [`Renderer::set_divergence_counters`](super::Renderer::set_divergence_counters) compiles the
//! counting code in. The word layout is `crate::layout::divergence` on both sides.

use std::fmt;

use crate::layout::divergence as div;

/// What the queries of one slot did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SlotCounts {
    /// Queries (rays) traced.
    pub rays: u64,
    /// BIH nodes entered, both levels.
    pub nodes: u64,
    pub triangles: u64,
    /// Traversal-loop iterations, counted once per subgroup.
    pub iterations: u64,
    /// Lanes active in those iterations, summed.
    pub active_lanes: u64,
    /// Subgroup-clock ticks from each query's start to its end, summed over the rays (0
    /// unless [`Divergence::clock`]).
    pub cycles: u64,
}

impl SlotCounts {
    fn add(&mut self, o: &SlotCounts) {
        self.rays += o.rays;
        self.nodes += o.nodes;
        self.triangles += o.triangles;
        self.iterations += o.iterations;
        self.active_lanes += o.active_lanes;
        self.cycles += o.cycles;
    }

    pub fn nodes_per_ray(&self) -> f64 {
        self.nodes as f64 / self.rays.max(1) as f64
    }

    pub fn triangles_per_ray(&self) -> f64 {
        self.triangles as f64 / self.rays.max(1) as f64
    }

    /// Mean subgroup-clock ticks a query took, start to end (meaningful only with
    /// [`Divergence::clock`]).
    pub fn cycles_per_ray(&self) -> f64 {
        self.cycles as f64 / self.rays.max(1) as f64
    }
}

/// The counters of one render or trace batch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Divergence {
    /// The subgroup size the kernel ran with (0 if nothing was traced).
    pub subgroup_size: u32,
    /// Whether the kernels read the subgroup clock (VK_KHR_shader_clock), so that
    /// [`SlotCounts::cycles`] holds ticks.
    pub clock: bool,
    /// Index `b < 8`: closest-hit queries of bounce `b` (0: camera rays); 8: bounce 8 and
    /// beyond; [`Divergence::SHADOW`]: any-hit (shadow) queries.
    pub slots: [SlotCounts; div::SLOTS as usize],
}

impl Divergence {
    pub const SHADOW: usize = div::SHADOW_SLOT as usize;

    /// Decodes the GPU buffer's words, written by kernels that read the clock or not.
    pub fn from_words(words: &[u32], clock: bool) -> Divergence {
        assert_eq!(words.len(), div::WORDS as usize, "divergence buffer size");
        let counter = |slot: u32, field: u32| {
            let at = (1 + 2 * (slot * div::FIELDS + field)) as usize;
            words[at] as u64 | (words[at + 1] as u64) << 32
        };
        let mut d = Divergence { subgroup_size: words[div::SUBGROUP_SIZE as usize], clock, ..Default::default() };
        for (s, slot) in d.slots.iter_mut().enumerate() {
            let s = s as u32;
            *slot = SlotCounts {
                rays: counter(s, div::RAYS),
                nodes: counter(s, div::NODES),
                triangles: counter(s, div::TRIANGLES),
                iterations: counter(s, div::ITERATIONS),
                active_lanes: counter(s, div::ACTIVE_LANES),
                cycles: counter(s, div::CYCLES),
            };
        }
        d
    }

    /// Sums another batch's counters into these.
    pub fn accumulate(&mut self, o: &Divergence) {
        self.subgroup_size = self.subgroup_size.max(o.subgroup_size);
        self.clock |= o.clock;
        for (a, b) in self.slots.iter_mut().zip(&o.slots) {
            a.add(b);
        }
    }

    /// All slots together.
    pub fn total(&self) -> SlotCounts {
        let mut t = SlotCounts::default();
        for s in &self.slots {
            t.add(s);
        }
        t
    }

    /// Active lanes ÷ (iterations × subgroup size) of `counts`: 1 when every lane of every
    /// subgroup traverses at every step; None when nothing was traversed.
    pub fn simd_utilisation(&self, counts: &SlotCounts) -> Option<f64> {
        (counts.iterations > 0 && self.subgroup_size > 0)
            .then(|| counts.active_lanes as f64 / (counts.iterations as f64 * self.subgroup_size as f64))
    }

    fn slot_name(s: usize) -> String {
        match s {
            0 => "camera".into(),
            Self::SHADOW => "shadow".into(),
            8 => "bounce 8+".into(),
            b => format!("bounce {b}"),
        }
    }
}

impl fmt::Display for Divergence {
    /// A Markdown table: one row per slot that traced something, then the total.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let clock = if self.clock { " clock ticks/ray |" } else { "" };
        writeln!(f, "| queries | rays | SIMD utilisation | nodes/ray | triangles/ray |{clock}")?;
        writeln!(f, "|---|---|---|---|---|{}", if self.clock { "---|" } else { "" })?;
        let row = |f: &mut fmt::Formatter<'_>, name: &str, c: &SlotCounts| {
            let u = self.simd_utilisation(c).map_or("-".into(), |u| format!("{:.1}%", 100.0 * u));
            let ticks = if self.clock { format!(" {:.0} |", c.cycles_per_ray()) } else { String::new() };
            writeln!(f, "| {name} | {} | {u} | {:.2} | {:.2} |{ticks}", c.rays, c.nodes_per_ray(), c.triangles_per_ray())
        };
        for (s, c) in self.slots.iter().enumerate().filter(|(_, c)| c.rays > 0) {
            row(f, &Self::slot_name(s), c)?;
        }
        row(f, "all", &self.total())?;
        write!(f, "(subgroup size {})", self.subgroup_size)
    }
}
