//! The pure-Rust backend: an obvhs compressed wide BVH (CWBVH) with our own node and
//! triangle tests, because the library's node test ignores `tmin` (it clamps to 1e-4 world
//! units), its triangle test is not watertight, and its traversal stack overflows silently.

use super::triangle::WatertightRay;
use super::{Backend, BuildOptions, Coherence, Hit, Mesh, Quality, Ray};
use glam::{UVec2, Vec3, Vec3A};
use obvhs::cwbvh::node::{extract_byte64, CwBvhNode};
use obvhs::cwbvh::CwBvh;
use obvhs::faststack::FastStack;
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;
use std::time::Duration;

pub struct BvhBackend {
    bvh: CwBvh,
    /// Triangles in BVH slot order: reading them through `primitive_indices` cost a third of
    /// the throughput (see shared/notes/obvhs.md).
    tris: Vec<[Vec3; 3]>,
    /// Slot → scene triangle id.
    prim_ids: Vec<u32>,
    /// Traversal stack capacity: one entry per tree level is enough.
    stack_capacity: usize,
}

impl BvhBackend {
    pub fn build(mesh: &Mesh, options: BuildOptions) -> BvhBackend {
        let tris: Vec<Triangle> = mesh
            .indices
            .iter()
            .map(|t| Triangle { v0: mesh.positions[t[0] as usize], v1: mesh.positions[t[1] as usize], v2: mesh.positions[t[2] as usize] })
            .collect();
        if tris.is_empty() {
            return BvhBackend { bvh: CwBvh::default(), tris: Vec::new(), prim_ids: Vec::new(), stack_capacity: 1 };
        }
        // Presets with pre-splitting can reference a triangle from several leaves; that is
        // harmless for closest hit and occlusion.
        let params = match options.quality {
            Quality::Low => BvhBuildParams::fast_build(),
            Quality::Medium => BvhBuildParams::medium_build(),
            Quality::High => BvhBuildParams::slow_build(),
        };
        let bvh = obvhs::cwbvh::builder::build_cwbvh_from_tris(&tris, params, &mut Duration::default());
        let slot_tris = bvh
            .primitive_indices
            .iter()
            .map(|&i| {
                let t = &tris[i as usize];
                [t.v0.into(), t.v1.into(), t.v2.into()]
            })
            .collect();
        let stack_capacity = tree_depth(&bvh) + 1;
        BvhBackend { prim_ids: bvh.primitive_indices.clone(), bvh, tris: slot_tris, stack_capacity }
    }

    #[inline]
    fn trace<const ANY_HIT: bool>(&self, ray: &Ray, stack: &mut Vec<UVec2>) -> Hit {
        if self.bvh.nodes.is_empty() {
            return Hit::MISS;
        }
        // One dispatch per ray on the dominant axis, so the triangle tests index statically.
        let wt = WatertightRay::new(ray.org.into(), ray.dir.into());
        match wt.dominant_axis() {
            0 => self.trace_axes::<1, 2, 0, ANY_HIT>(ray, &wt, stack),
            1 => self.trace_axes::<2, 0, 1, ANY_HIT>(ray, &wt, stack),
            _ => self.trace_axes::<0, 1, 2, ANY_HIT>(ray, &wt, stack),
        }
    }

    #[inline(always)]
    fn trace_axes<const KX: usize, const KY: usize, const KZ: usize, const ANY_HIT: bool>(
        &self,
        ray: &Ray,
        wt: &WatertightRay,
        stack: &mut Vec<UVec2>,
    ) -> Hit {
        let mut best = Hit::MISS;
        let mut node_ray = NodeRay::new(ray);
        let mut state = Traversal::new(&self.bvh, ray.dir.into(), stack);
        let mut node: &CwBvhNode;
        'traversal: {
            obvhs::traverse!(self.bvh, node, state, node_ray.intersect(node, state.oct_inv4), {
                let slot = state.primitive_id as usize;
                let [p0, p1, p2] = self.tris[slot];
                if let Some((t, u, v)) = wt.intersect_axes::<KX, KY, KZ>(p0, p1, p2, ray.tmin, node_ray.tmax) {
                    let prim = self.prim_ids[slot];
                    // Never the ray's own triangle (see `Backend`): the conservative test above
                    // has not been seen to report it, but the rule is both backends'.
                    if prim != ray.origin {
                        best = Hit { t, prim, u, v };
                        if ANY_HIT {
                            break 'traversal;
                        }
                        node_ray.shrink(t);
                    }
                }
            });
        }
        best
    }
}

impl Backend for BvhBackend {
    fn intersect(&self, rays: &[Ray], hits: &mut [Hit], _coherence: Coherence) {
        let mut stack = Vec::with_capacity(self.stack_capacity);
        for (ray, hit) in rays.iter().zip(hits.iter_mut()) {
            *hit = self.trace::<false>(ray, &mut stack);
        }
    }

    fn occluded(&self, rays: &[Ray], occluded: &mut [bool]) {
        let mut stack = Vec::with_capacity(self.stack_capacity);
        for (ray, o) in rays.iter().zip(occluded.iter_mut()) {
            *o = self.trace::<true>(ray, &mut stack).is_hit();
        }
    }

    fn describe(&self) -> String {
        format!("bvh (obvhs CWBVH, {} nodes, depth {})", self.bvh.nodes.len(), self.stack_capacity - 1)
    }
}

/// Depth of the node tree, which bounds the traversal stack.
fn tree_depth(bvh: &CwBvh) -> usize {
    let mut max_depth = 0;
    let mut todo = vec![(0usize, 1usize)];
    while let Some((index, depth)) = todo.pop() {
        max_depth = max_depth.max(depth);
        let node = &bvh.nodes[index];
        for child in 0..8 {
            if !node.is_child_empty(child) && !node.is_leaf(child) {
                todo.push((node.child_node_index(child) as usize, depth + 1));
            }
        }
    }
    max_depth
}

/// The traversal state `obvhs::traverse!` expects, with a growable stack instead of the
/// library's fixed 32 entries that silently overwrite on overflow.
struct Traversal<'s> {
    stack: VecStack<'s>,
    current_group: UVec2,
    primitive_group: UVec2,
    oct_inv4: u32,
    primitive_id: u32,
    hitmask: u32,
}

impl<'s> Traversal<'s> {
    #[inline]
    fn new(bvh: &CwBvh, dir: Vec3, stack: &'s mut Vec<UVec2>) -> Self {
        stack.clear();
        let fresh = bvh.new_traversal(dir.into());
        Traversal {
            stack: VecStack(stack),
            current_group: fresh.current_group,
            primitive_group: fresh.primitive_group,
            oct_inv4: fresh.oct_inv4,
            primitive_id: 0,
            hitmask: 0,
        }
    }
}

struct VecStack<'s>(&'s mut Vec<UVec2>);

impl FastStack<UVec2> for VecStack<'_> {
    #[inline(always)]
    fn push(&mut self, v: UVec2) {
        self.0.push(v);
    }
    #[inline(always)]
    fn pop_fast(&mut self) -> UVec2 {
        self.0.pop().unwrap_or_default()
    }
    #[inline(always)]
    fn pop(&mut self) -> Option<UVec2> {
        self.0.pop()
    }
    #[inline(always)]
    fn len(&self) -> usize {
        self.0.len()
    }
    #[inline(always)]
    fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
    #[inline(always)]
    fn clear(&mut self) {
        self.0.clear()
    }
}

/// 1 + 2γ(3): the relative rounding error of a slab distance.
const WIDEN: f32 = 1.0 + 2.0 * 3.0 * f32::EPSILON * 0.5 / (1.0 - 3.0 * f32::EPSILON * 0.5);

/// A ray prepared for the quantised child-box test.
struct NodeRay {
    org: Vec3A,
    dir_neg: [bool; 3],
    inv_dir: Vec3A,
    tmin: f32,
    tmax: f32,
    /// `tmax` widened by the slab test's rounding error, so boxes touching the hit are kept.
    tmax_node: f32,
}

impl NodeRay {
    #[inline]
    fn new(ray: &Ray) -> NodeRay {
        // A zero component's reciprocal is a huge finite value rather than ±inf, so no slab
        // computes 0·inf = NaN; unlike obvhs we never shrink genuine small reciprocals.
        let inv = |d: f32| if d.abs() < 1e-30 { 1e30f32.copysign(d) } else { 1.0 / d };
        let inv_dir = Vec3A::new(inv(ray.dir.x), inv(ray.dir.y), inv(ray.dir.z));
        let mut r = NodeRay {
            org: ray.org,
            // From the reciprocal's sign, not `dir < 0`: a -0.0 component has a negative
            // reciprocal, and swapping the slab ends by the other sign culled every box.
            dir_neg: [inv_dir.x < 0.0, inv_dir.y < 0.0, inv_dir.z < 0.0],
            inv_dir,
            tmin: ray.tmin,
            tmax: ray.tmax,
            tmax_node: 0.0,
        };
        r.shrink(ray.tmax);
        r
    }

    #[inline(always)]
    fn shrink(&mut self, t: f32) {
        self.tmax = t;
        self.tmax_node = t * WIDEN;
    }

    /// The child hit mask for `node` (a copy of obvhs's SSE test that honours `tmin`).
    #[inline(always)]
    fn intersect(&self, node: &CwBvhNode, oct_inv4: u32) -> u32 {
        #[cfg(target_arch = "x86_64")]
        {
            self.intersect_sse(node, oct_inv4)
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            self.intersect_scalar(node, oct_inv4)
        }
    }

    #[cfg(not(target_arch = "x86_64"))]
    #[inline(always)]
    fn intersect_scalar(&self, node: &CwBvhNode, oct_inv4: u32) -> u32 {
        let scale = node.compute_extent() * self.inv_dir;
        let shift = (Vec3A::from(node.p) - self.org) * self.inv_dir;
        let (child_bits8, bit_index8) = node.get_child_and_index_bits(oct_inv4);
        let mut hit_mask = 0;
        for child in 0..8 {
            let lo = Vec3A::new(node.child_min_x[child] as f32, node.child_min_y[child] as f32, node.child_min_z[child] as f32);
            let hi = Vec3A::new(node.child_max_x[child] as f32, node.child_max_y[child] as f32, node.child_max_z[child] as f32);
            let t_lo = lo * scale + shift;
            let t_hi = hi * scale + shift;
            let near = t_lo.min(t_hi).max_element().max(self.tmin);
            let far = (t_lo.max(t_hi).min_element() * WIDEN).min(self.tmax_node);
            if near <= far {
                hit_mask |= extract_byte64(child_bits8, child) << extract_byte64(bit_index8, child);
            }
        }
        hit_mask
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn intersect_sse(&self, node: &CwBvhNode, oct_inv4: u32) -> u32 {
        use std::arch::x86_64::*;
        let scale = node.compute_extent() * self.inv_dir;
        let shift = (Vec3A::from(node.p) - self.org) * self.inv_dir;
        let (child_bits8, bit_index8) = node.get_child_and_index_bits(oct_inv4);
        let mut hit_mask = 0u32;
        #[inline(always)]
        fn quads(v: &[u8; 8], i: usize) -> __m128 {
            // SAFETY: i ∈ {0, 1}, so indices stay within the 8-byte array; SSE2 is baseline.
            unsafe {
                _mm_set_ps(
                    *v.get_unchecked(i * 4 + 3) as f32,
                    *v.get_unchecked(i * 4 + 2) as f32,
                    *v.get_unchecked(i * 4 + 1) as f32,
                    *v.get_unchecked(i * 4) as f32,
                )
            }
        }
        // SAFETY: SSE2 is part of the x86_64 baseline; all operands are registers.
        unsafe {
            let axis = |lo: &[u8; 8], hi: &[u8; 8], neg: bool, s: f32, o: f32, i: usize| {
                let (near, far) = if neg { (quads(hi, i), quads(lo, i)) } else { (quads(lo, i), quads(hi, i)) };
                let (s, o) = (_mm_set1_ps(s), _mm_set1_ps(o));
                (_mm_add_ps(_mm_mul_ps(near, s), o), _mm_add_ps(_mm_mul_ps(far, s), o))
            };
            for i in 0..2 {
                let (nx, fx) = axis(&node.child_min_x, &node.child_max_x, self.dir_neg[0], scale.x, shift.x, i);
                let (ny, fy) = axis(&node.child_min_y, &node.child_max_y, self.dir_neg[1], scale.y, shift.y, i);
                let (nz, fz) = axis(&node.child_min_z, &node.child_max_z, self.dir_neg[2], scale.z, shift.z, i);
                let near = _mm_max_ps(_mm_max_ps(nx, ny), _mm_max_ps(nz, _mm_set1_ps(self.tmin)));
                // Widen each box's exit by the slab test's rounding error (pbrt-v4 §6.1.2), so a
                // ray through a shared box face or edge is kept by both neighbours.
                let far = _mm_mul_ps(_mm_min_ps(_mm_min_ps(fx, fy), fz), _mm_set1_ps(WIDEN));
                let far = _mm_min_ps(far, _mm_set1_ps(self.tmax_node));
                let mask = _mm_movemask_ps(_mm_cmple_ps(near, far));
                for j in 0..4 {
                    if mask & (1 << j) != 0 {
                        let child = i * 4 + j;
                        hit_mask |= extract_byte64(child_bits8, child) << extract_byte64(bit_index8, child);
                    }
                }
            }
        }
        hit_mask
    }
}
