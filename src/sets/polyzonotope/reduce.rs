//! Compaction, enclosure of two sets, degree limits, order reduction and restructuring of
//! polynomial zonotopes (thesis sec. 2.6.3; CORA `compact`, `reduce`, `restructure`).

use super::*;

impl PolyZonotope {
    /// Merges generators with equal exponent vectors, moves constant monomials into the centre,
    /// drops zero generators and unused factors (CORA `compact`).
    pub fn compact(&self) -> PolyZonotope {
        let n = self.dim();
        let p = self.ids.len();
        let mut center = self.center.clone();
        // Exponent columns are contiguous (column-major): keyed by slice, no copies. The
        // merged generators accumulate in first-occurrence order.
        let exps_all = self.exponents.as_slice();
        let gens_all = self.dependent.as_slice();
        let mut index: HashMap<&[u32], usize> = HashMap::new();
        let mut cols: Vec<f64> = Vec::new();
        let mut exps: Vec<&[u32]> = Vec::new();
        for k in 0..self.num_dependent() {
            let e = &exps_all[k * p..(k + 1) * p];
            let g = &gens_all[k * n..(k + 1) * n];
            if e.iter().all(|&x| x == 0) {
                for (c, v) in center.iter_mut().zip(g) {
                    *c += v;
                }
                continue;
            }
            match index.get(e) {
                Some(&j) => {
                    for (c, v) in cols[j * n..(j + 1) * n].iter_mut().zip(g) {
                        *c += v;
                    }
                }
                None => {
                    index.insert(e, exps.len());
                    cols.extend_from_slice(g);
                    exps.push(e);
                }
            }
        }
        let col = |j: usize| &cols[j * n..(j + 1) * n];
        let keep: Vec<usize> = (0..exps.len())
            .filter(|&j| col(j).iter().any(|&v| v != 0.0))
            .collect();
        let used_rows: Vec<usize> = (0..p)
            .filter(|&r| keep.iter().any(|&j| exps[j][r] != 0))
            .collect();
        let mut dependent = Vec::with_capacity(n * keep.len());
        for &j in &keep {
            dependent.extend_from_slice(col(j));
        }
        let dependent = DMatrix::from_vec(n, keep.len(), dependent);
        let exponents = DMatrix::from_fn(used_rows.len(), keep.len(), |r, j| {
            exps[keep[j]][used_rows[r]]
        });
        let ids = used_rows.iter().map(|&r| self.ids[r]).collect();
        let ind_keep: Vec<usize> = (0..self.num_independent())
            .filter(|&j| self.independent.column(j).iter().any(|&v| v != 0.0))
            .collect();
        PolyZonotope::from_parts(
            center,
            dependent,
            select_columns(&self.independent, &ind_keep),
            exponents,
            ids,
        )
    }

    /// Convex combination with shared factors (spec §6.6 item 11, CORA `polyZonotope/enclose`):
    /// `{½(1+λ)a(α) + ½(1−λ)b(α) | λ ∈ [−1, 1]}` with one fresh dependent factor λ (returned
    /// last in `ids`). Contains both operands and every convex combination of points of `self`
    /// and `other` taken at the *same* dependent factors. The independent generators are paired
    /// column by column as in [`Zonotope::enclose`]: `½(Gᵃ + Gᵇ)`, `½(Gᵃ − Gᵇ)`, then the
    /// unpaired rest (for `μa + (1−μ)b` with values `β₁, β₂` the new values are
    /// `μβ₁ ± (1−μ)β₂ ∈ [−1, 1]`), so a set and its linear image with columns in the same order,
    /// like `Rδ` and `e^{Ar}Rδ ⊕ P`, are not counted twice.
    pub fn enclose(&self, other: &PolyZonotope) -> SetResult<PolyZonotope> {
        check_dim("enclose", self.dim(), other.dim())?;
        let (ids, ea, eb) =
            merge_exponents(&self.ids, &self.exponents, &other.ids, &other.exponents);
        let lambda = fresh_ids(1)[0];
        let p = ids.len();
        let n = self.dim();
        let (ha, hb) = (self.num_dependent(), other.num_dependent());
        // Columns: ½G_a (λ⁰), ½G_b (λ⁰), ½(c_a − c_b) (λ¹), ½G_a (λ¹), −½G_b (λ¹).
        let cols = 2 * ha + 2 * hb + 1;
        let mut g = DMatrix::zeros(n, cols);
        let mut e = DMatrix::<u32>::zeros(p + 1, cols);
        let mut col = 0;
        for (group, (gm, em, sign, lam)) in [
            (&self.dependent, &ea, 0.5, 0u32),
            (&other.dependent, &eb, 0.5, 0),
            (&self.dependent, &ea, 0.5, 1),
            (&other.dependent, &eb, -0.5, 1),
        ]
        .into_iter()
        .enumerate()
        {
            for k in 0..gm.ncols() {
                g.column_mut(col).copy_from(&(gm.column(k) * sign));
                for r in 0..p {
                    e[(r, col)] = em[(r, k)];
                }
                e[(p, col)] = lam;
                col += 1;
            }
            if group == 1 {
                g.column_mut(col)
                    .copy_from(&((&self.center - &other.center) * 0.5));
                e[(p, col)] = 1;
                col += 1;
            }
        }
        let center = self.center.zip_map(&other.center, |a, b| 0.5 * a + 0.5 * b);
        let out = PolyZonotope::from_parts(
            center,
            g,
            paired_independent(&self.independent, &other.independent),
            e,
            [ids, vec![lambda]].concat(),
        );
        Ok(out.into_compact())
    }

    /// Encloses every monomial of total degree above `max_degree` by a zonotope (Prop. 4.4)
    /// whose generators become independent: an outer approximation that bounds the degree
    /// growth of repeated quadratic maps.
    pub fn limit_degree(&self, max_degree: u32) -> PolyZonotope {
        let (low, high): (Vec<usize>, Vec<usize>) =
            (0..self.num_dependent()).partition(|&k| self.monomial_degree(k) <= max_degree as u64);
        if high.is_empty() {
            return self.clone();
        }
        let n = self.dim();
        let removed = PolyZonotope::from_parts(
            DVector::zeros(n),
            select_columns(&self.dependent, &high),
            DMatrix::zeros(n, 0),
            select_columns_u32(&self.exponents, &high),
            self.ids.clone(),
        )
        .to_zonotope();
        PolyZonotope::from_parts(
            &self.center + removed.center(),
            select_columns(&self.dependent, &low),
            hcat(&self.independent, removed.generators()),
            select_columns_u32(&self.exponents, &low),
            self.ids.clone(),
        )
        .into_compact()
    }

    /// [`PolyZonotope::limit_degree`] of an owned set: returned as is when no monomial
    /// exceeds `max_degree`.
    pub fn into_limited_degree(self, max_degree: u32) -> PolyZonotope {
        if (0..self.num_dependent()).all(|k| self.monomial_degree(k) <= max_degree as u64) {
            self
        } else {
            self.limit_degree(max_degree)
        }
    }

    /// Order reduction ([61, Prop. 16], CORA `reduce`, spec §8.4): keeps the `n·o − n` longest
    /// generators (even-exponent dependent generators counted at half length), encloses the rest
    /// by a zonotope reduced to a parallelotope with `method`, adds it as independent generators.
    pub fn reduce(&self, method: ReductionMethod, order: usize) -> SetResult<PolyZonotope> {
        let pz = if self.is_compact() {
            self.clone()
        } else {
            self.compact()
        };
        pz.reduce_compact(method, order)
    }

    /// [`PolyZonotope::reduce`] of an owned set: an already compact set is not copied.
    pub fn reduced(self, method: ReductionMethod, order: usize) -> SetResult<PolyZonotope> {
        self.into_compact().reduce_compact(method, order)
    }

    /// The reduction of a compact set.
    pub(super) fn reduce_compact(
        self,
        method: ReductionMethod,
        order: usize,
    ) -> SetResult<PolyZonotope> {
        self.reduce_compact_with(&[], method, order)
    }

    /// `(self ⊕ Z₁ ⊕ … ⊕ Z_k + v).reduce(method, order)` for zonotopes `zs`: the same set, bit
    /// for bit, as [`PolyZonotope::into_minkowski_sum_zonotope`] of `Z₁ ⊕ … ⊕ Z_k`
    /// ([`Zonotope::minkowski_sum`] in that order), [`PolyZonotope::translated`] by `v` and
    /// [`PolyZonotope::reduced`], but without building the sum: the zonotopes' generators (often
    /// thousands: the particular solution of the dynamic error) are ranked and boxed where
    /// they are, and only the kept ones are copied.
    pub fn into_reduced_sum_with_zonotopes(
        mut self,
        zs: &[&Zonotope],
        v: &DVector<f64>,
        method: ReductionMethod,
        order: usize,
    ) -> SetResult<PolyZonotope> {
        for z in zs {
            check_dim("minkowski_sum_zonotope", self.dim(), z.dim())?;
        }
        check_dim("translate", self.dim(), v.len())?;
        let Some((first, rest)) = zs.split_first() else {
            return self.translated(v)?.reduced(method, order);
        };
        if !self.is_compact() {
            let mut sum = (*first).clone();
            for z in rest {
                sum = sum.minkowski_sum(z)?;
            }
            return self
                .into_minkowski_sum_zonotope(&sum)?
                .translated(v)?
                .reduced(method, order);
        }
        // The centre in the order of the materialized path.
        let mut z_center = first.center().clone();
        for z in rest {
            z_center = &z_center + z.center();
            check_finite("center", z_center.iter())?;
        }
        self.center += &z_center;
        self.center += v;
        let blocks: Vec<&DMatrix<f64>> = zs.iter().map(|z| z.generators()).collect();
        self.reduce_compact_with(&blocks, method, order)
    }

    /// [`PolyZonotope::reduce_compact`] of `self` with the columns of `blocks` appended to its
    /// independent generators (zero columns left out, as [`PolyZonotope::compact`] does):
    /// the sums and the ranking run over the columns where they are.
    pub(super) fn reduce_compact_with(
        self,
        blocks: &[&DMatrix<f64>],
        method: ReductionMethod,
        order: usize,
    ) -> SetResult<PolyZonotope> {
        if order == 0 {
            return Err(SetError::Invalid("reduction order must be ≥ 1".into()));
        }
        let pz = self;
        let n = pz.dim();
        let mut ind: Vec<&[f64]> = pz.independent.as_slice().chunks_exact(n).collect();
        for b in blocks {
            ind.extend(
                b.as_slice()
                    .chunks_exact(n)
                    .filter(|c| c.iter().any(|&v| v != 0.0)),
            );
        }
        let (h, q) = (pz.num_dependent(), ind.len());
        if h + q <= n * order {
            if blocks.is_empty() {
                return Ok(pz);
            }
            let independent = from_columns(n, ind.iter().copied());
            return Ok(PolyZonotope::from_parts(
                pz.center,
                pz.dependent,
                independent,
                pz.exponents,
                pz.ids,
            ));
        }
        let keep_count = n * (order - 1);
        let mut len: Vec<(f64, usize)> = Vec::with_capacity(h + q);
        for k in 0..h {
            let g = pz.dependent.column(k);
            len.push((
                if pz.even_monomial(k) { 0.25 } else { 1.0 } * g.norm_squared(),
                k,
            ));
        }
        for (k, c) in ind.iter().enumerate() {
            // nalgebra's norm (not a plain sum): the same rounding as a column of a matrix.
            len.push((DVectorView::from_slice(c, n).norm_squared(), h + k));
        }
        // Longest first; ties: lower index kept. A total order, so the kept set is exactly
        // the first `keep_count` of the sorted order: a partition in O(h + q), not a sort.
        let longest_first =
            |a: &(f64, usize), b: &(f64, usize)| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1));
        if keep_count < len.len() {
            len.select_nth_unstable_by(keep_count, longest_first);
        }
        let mut kept = vec![false; h + q];
        for x in &len[..keep_count] {
            kept[x.1] = true;
        }
        let (mut kd, mut ki, mut rd, mut ri) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (idx, &keep) in kept.iter().enumerate() {
            match (idx < h, keep) {
                (true, true) => kd.push(idx),
                (true, false) => rd.push(idx),
                (false, true) => ki.push(idx - h),
                (false, false) => ri.push(idx - h),
            }
        }
        let boxed = match method {
            ReductionMethod::Girard | ReductionMethod::Combastel => {
                pz.removed_axis_box(&rd, ri.iter().map(|&k| ind[k]))?
            }
            ReductionMethod::Pca => PolyZonotope::from_parts(
                DVector::zeros(n),
                select_columns(&pz.dependent, &rd),
                from_columns(n, ri.iter().map(|&k| ind[k])),
                select_columns_u32(&pz.exponents, &rd),
                pz.ids.clone(),
            )
            .to_zonotope()
            .reduce_to_parallelotope(method)?,
        };
        let kept_independent = from_columns(n, ki.iter().map(|&k| ind[k]));
        let out = PolyZonotope::from_parts(
            &pz.center + boxed.center(),
            select_columns(&pz.dependent, &kd),
            hcat(&kept_independent, boxed.generators()),
            select_columns_u32(&pz.exponents, &kd),
            pz.ids.clone(),
        );
        Ok(out.into_compact())
    }

    /// The axis-aligned box of the zonotope enclosure (Prop. 4.4) of the dependent columns `rd`
    /// and the independent columns `ri` of a compact set: what
    /// `to_zonotope().reduce_to_parallelotope(Girard)` of those columns gives, bit for bit (the
    /// same sums in the same order), without copying the columns. Zero radii give no column.
    pub(super) fn removed_axis_box<'c>(
        &self,
        rd: &[usize],
        ri: impl Iterator<Item = &'c [f64]>,
    ) -> SetResult<Zonotope> {
        let n = self.dim();
        let mut center = vec![0.0; n];
        let mut radius = vec![0.0f64; n];
        let dep = self.dependent.as_slice();
        for &k in rd {
            let g = &dep[k * n..(k + 1) * n];
            if self.even_monomial(k) {
                for ((c, r), v) in center.iter_mut().zip(radius.iter_mut()).zip(g) {
                    *c += v * 0.5;
                    *r += (v * 0.5).abs();
                }
            } else {
                add_abs(&mut radius, g);
            }
        }
        for col in ri {
            add_abs(&mut radius, col);
        }
        let radius = DVector::from_vec(radius);
        Ok(
            Zonotope::new(DVector::from_vec(center), DMatrix::from_diagonal(&radius))?
                .without_zero_generators(),
        )
    }

    /// Whether [`PolyZonotope::compact`] would return the set unchanged: no constant, zero or
    /// repeated exponent column, every factor used, no zero independent generator.
    pub(super) fn is_compact(&self) -> bool {
        let p = self.ids.len();
        let n = self.dim();
        let exps = self.exponents.as_slice();
        let mut used = vec![false; p];
        let mut seen: HashSet<&[u32]> = HashSet::with_capacity(self.num_dependent());
        for k in 0..self.num_dependent() {
            let e = &exps[k * p..(k + 1) * p];
            let mut constant = true;
            for (u, &x) in used.iter_mut().zip(e) {
                if x != 0 {
                    *u = true;
                    constant = false;
                }
            }
            if constant || !seen.insert(e) {
                return false;
            }
        }
        let nonzero_columns = |m: &DMatrix<f64>| {
            m.as_slice()
                .chunks_exact(n.max(1))
                .all(|c| c.iter().any(|&v| v != 0.0))
        };
        used.iter().all(|&u| u)
            && nonzero_columns(&self.dependent)
            && nonzero_columns(&self.independent)
    }

    /// [`PolyZonotope::compact`] of an owned set: an already compact set is returned as is.
    pub fn into_compact(self) -> PolyZonotope {
        if self.is_compact() {
            self
        } else {
            self.compact()
        }
    }

    /// Makes the independent generators dependent: they are enclosed by a parallelotope
    /// (`method`) whose n generators get fresh factor ids (CORA `restructure`, simplified; the
    /// thesis does not use it, spec §8.5). Dependent generators are kept unchanged.
    pub fn restructure(&self, method: ReductionMethod) -> SetResult<PolyZonotope> {
        let pz = self.compact();
        if pz.num_independent() == 0 {
            return Ok(pz);
        }
        let z = Zonotope::from_parts_unchecked(DVector::zeros(pz.dim()), pz.independent.clone())
            .reduce_to_parallelotope(method)?;
        let k = z.num_generators();
        let new_ids = fresh_ids(k);
        let p = pz.ids.len();
        let mut e = DMatrix::zeros(p + k, pz.num_dependent() + k);
        e.view_mut((0, 0), (p, pz.num_dependent()))
            .copy_from(&pz.exponents);
        for j in 0..k {
            e[(p + j, pz.num_dependent() + j)] = 1;
        }
        Ok(PolyZonotope::from_parts(
            pz.center.clone(),
            hcat(&pz.dependent, z.generators()),
            DMatrix::zeros(pz.dim(), 0),
            e,
            [pz.ids.clone(), new_ids].concat(),
        ))
    }
}
