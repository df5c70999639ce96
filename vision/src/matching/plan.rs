//! Coarse-to-fine search plans over a bank laid out on the finest grid of a viewpoint
//! [`Hierarchy`] (template index = `view * inplane_steps + roll`, as in
//! [`crate::viewpoints::TemplateGrid::index`]).
//!
//! A plan picks the coarse candidates (the views of a coarser level, which are also views
//! of the fine grid since icosphere subdivision keeps the old vertices, at every
//! `roll_stride`-th roll) and, for each coarse candidate, its children: the fine views that
//! descend from the coarse view through the hierarchy, at the rolls within `roll_spread`
//! steps of the coarse roll. With `rings` >= 1 the children also include the descendants
//! of the coarse view's icosphere neighbours (`rings` edges away), so that a query whose
//! view lies near the border of two coarse cells is reached from either. Built once at start-up; searching allocates nothing beyond the
//! caller's scratch vector.

use super::{match_coarse_to_fine, MatchError, MatchParams, TemplateSet, TopK};
use crate::viewpoints::Hierarchy;

/// Coarse candidates and their children, as template indices of the fine grid.
#[derive(Debug, Clone)]
pub struct SearchPlan {
    coarse: Vec<u32>,
    /// `offsets[t]..offsets[t + 1]` indexes `flat` for template `t`'s children.
    offsets: Vec<u32>,
    flat: Vec<u32>,
}

impl SearchPlan {
    /// A plan whose coarse level is `h.grids()[coarse_level]` and whose fine level (the
    /// bank's grid) is the last grid of `h`. `roll_stride` >= 1 thins the coarse rolls;
    /// children take rolls `r - roll_spread ..= r + roll_spread` (wrapping) of the views
    /// descending from the coarse view and from its neighbours up to `rings` edges away.
    pub fn from_hierarchy(
        h: &Hierarchy,
        coarse_level: usize,
        roll_stride: u32,
        roll_spread: u32,
        rings: u32,
    ) -> Result<Self, MatchError> {
        let grids = h.grids();
        if grids.is_empty() || coarse_level + 1 >= grids.len() || roll_stride == 0 {
            return Err(MatchError::Dims(format!(
                "plan: coarse level {coarse_level} of {} levels, roll stride {roll_stride}",
                grids.len()
            )));
        }
        let fine = &grids[grids.len() - 1];
        let steps = fine.inplane_steps();
        let n = fine.num_poses();
        let mut per_template: Vec<Vec<u32>> = vec![Vec::new(); n];
        let mut coarse = Vec::new();
        for v in 0..grids[coarse_level].num_views() {
            // Fine views descending from coarse view v and its neighbours within `rings`.
            let mut views = vec![v as u32];
            for _ in 0..rings {
                let ring: Vec<u32> = views
                    .iter()
                    .flat_map(|&u| grids[coarse_level].neighbours(u as usize).iter().copied())
                    .collect();
                views.extend(ring);
                views.sort_unstable();
                views.dedup();
            }
            for l in coarse_level..grids.len() - 1 {
                views = views
                    .iter()
                    .flat_map(|&u| h.children(l, u as usize).iter().copied())
                    .collect();
            }
            let rep = fine.nearest_view(grids[coarse_level].view_dir(v));
            for r in (0..steps).step_by(roll_stride as usize) {
                let t = fine.index(rep, r) as u32;
                coarse.push(t);
                let list = &mut per_template[t as usize];
                for &fv in &views {
                    for d in 0..=2 * roll_spread {
                        let roll = (r + steps * (roll_spread + 1) + d - roll_spread) % steps;
                        list.push(fine.index(fv as usize, roll) as u32);
                    }
                }
                list.sort_unstable();
                list.dedup();
            }
        }
        let mut offsets = Vec::with_capacity(n + 1);
        let mut flat = Vec::new();
        offsets.push(0);
        for l in &per_template {
            flat.extend_from_slice(l);
            offsets.push(flat.len() as u32);
        }
        Ok(Self {
            coarse,
            offsets,
            flat,
        })
    }

    /// The coarse candidates.
    pub fn coarse(&self) -> &[u32] {
        &self.coarse
    }

    /// The children of template `t` (empty for a template that is not coarse).
    pub fn children(&self, t: u32) -> &[u32] {
        let t = t as usize;
        if t + 1 >= self.offsets.len() {
            return &[];
        }
        &self.flat[self.offsets[t] as usize..self.offsets[t + 1] as usize]
    }

    /// The largest number of fine candidates a search with `k_coarse` can score; reserve
    /// the scratch vector to this once.
    pub fn max_fine(&self, k_coarse: usize) -> usize {
        let mut sizes: Vec<usize> = self
            .offsets
            .windows(2)
            .map(|w| (w[1] - w[0]) as usize)
            .collect();
        sizes.sort_unstable_by(|a, b| b.cmp(a));
        sizes.iter().take(k_coarse).map(|s| s + 1).sum()
    }

    /// Coarse-to-fine search: the best `k_coarse` coarse candidates, then the best `k` of
    /// them and their children.
    pub fn search(
        &self,
        query: &[i8],
        set: &TemplateSet<'_>,
        k_coarse: usize,
        scratch: &mut Vec<u32>,
        params: &MatchParams,
        k: usize,
    ) -> Result<TopK, MatchError> {
        match_coarse_to_fine(
            query,
            set,
            &self.coarse,
            k_coarse,
            |t, out| out.extend_from_slice(self.children(t)),
            scratch,
            params,
            k,
        )
    }
}
