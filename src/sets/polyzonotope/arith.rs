//! Maps and sums of polynomial zonotopes: linear and quadratic maps, Minkowski and exact sums,
//! Cartesian products (thesis sec. 2.6.3; Kochdumper & Althoff 2021).

use super::*;

impl PolyZonotope {
    /// `A·PZ = ⟨Ac, AG, AG_I, E, id⟩` ([61, Prop. 8]).
    pub fn linear_map(&self, a: &DMatrix<f64>) -> SetResult<PolyZonotope> {
        check_dim("linear_map", self.dim(), a.ncols())?;
        check_finite("matrix", a.iter())?;
        Ok(PolyZonotope::from_parts(
            a * &self.center,
            a * &self.dependent,
            a * &self.independent,
            self.exponents.clone(),
            self.ids.clone(),
        ))
    }

    pub fn translate(&self, v: &DVector<f64>) -> SetResult<PolyZonotope> {
        check_dim("translate", self.dim(), v.len())?;
        self.clone().translated(v)
    }

    /// [`PolyZonotope::translate`] of an owned set, without copying its generators.
    pub fn translated(mut self, v: &DVector<f64>) -> SetResult<PolyZonotope> {
        check_dim("translate", self.dim(), v.len())?;
        self.center += v;
        Ok(self)
    }

    /// Copy of `self` whose ids that also occur in `avoid` are replaced by fresh ones.
    pub(super) fn relabel_against(&self, avoid: &[u64]) -> PolyZonotope {
        let mut out = self.clone();
        let clash: Vec<usize> = (0..out.ids.len())
            .filter(|&i| avoid.contains(&out.ids[i]))
            .collect();
        let new = fresh_ids(clash.len());
        for (k, &i) in clash.iter().enumerate() {
            out.ids[i] = new[k];
        }
        out
    }

    /// Minkowski sum `A ⊕ B = {a + b}` with independent operands ([61, Prop. 9]): factor ids of
    /// `other` that clash with `self`'s are renamed, exponents are block-diagonal.
    pub fn minkowski_sum(&self, other: &PolyZonotope) -> SetResult<PolyZonotope> {
        check_dim("minkowski_sum", self.dim(), other.dim())?;
        let b = other.relabel_against(&self.ids);
        let ids = [self.ids.clone(), b.ids].concat();
        Ok(PolyZonotope::from_parts(
            &self.center + &b.center,
            hcat(&self.dependent, &b.dependent),
            hcat(&self.independent, &b.independent),
            blkdiag_u32(&self.exponents, &b.exponents),
            ids,
        ))
    }

    /// `PZ ⊕ Z`: the zonotope's generators become independent generators.
    pub fn minkowski_sum_zonotope(&self, z: &Zonotope) -> SetResult<PolyZonotope> {
        check_dim("minkowski_sum_zonotope", self.dim(), z.dim())?;
        let mut out = self.clone();
        out.center += z.center();
        out.independent = hcat(&self.independent, z.generators());
        Ok(out)
    }

    /// [`PolyZonotope::minkowski_sum_zonotope`] of an owned set: its independent generators
    /// are extended in place, not copied.
    pub fn into_minkowski_sum_zonotope(mut self, z: &Zonotope) -> SetResult<PolyZonotope> {
        check_dim("minkowski_sum_zonotope", self.dim(), z.dim())?;
        self.center += z.center();
        let (q, m) = (self.independent.ncols(), z.num_generators());
        let independent = std::mem::replace(&mut self.independent, DMatrix::zeros(0, 0));
        self.independent = independent.resize_horizontally(q + m, 0.0);
        self.independent.columns_mut(q, m).copy_from(z.generators());
        Ok(self)
    }

    /// Exact sum `A ⊕ₑ B = {a(α) + b(α)}`: shared ids denote the same factor
    /// (CORA `exactPlus`); `⊆ A ⊕ B`.
    pub fn exact_sum(&self, other: &PolyZonotope) -> SetResult<PolyZonotope> {
        check_dim("exact_sum", self.dim(), other.dim())?;
        let (ids, ea, eb) =
            merge_exponents(&self.ids, &self.exponents, &other.ids, &other.exponents);
        Ok(PolyZonotope::from_parts(
            &self.center + &other.center,
            hcat(&self.dependent, &other.dependent),
            hcat(&self.independent, &other.independent),
            hcat_u32(&ea, &eb),
            ids,
        )
        .into_compact())
    }

    /// Cartesian product with independent operands (clashing ids of `other` renamed).
    pub fn cartesian_product(&self, other: &PolyZonotope) -> PolyZonotope {
        let b = other.relabel_against(&self.ids);
        let ids = [self.ids.clone(), b.ids].concat();
        PolyZonotope::from_parts(
            vcat_vec(&self.center, &b.center),
            blkdiag(&self.dependent, &b.dependent),
            blkdiag(&self.independent, &b.independent),
            blkdiag_u32(&self.exponents, &b.exponents),
            ids,
        )
    }

    /// Cartesian product keeping shared ids as the same factor: `{[a(α); b(α)]}` (needed for
    /// extended states whose parts depend on the same initial-set factors).
    pub fn cartesian_product_dependent(&self, other: &PolyZonotope) -> PolyZonotope {
        let (ids, ea, eb) =
            merge_exponents(&self.ids, &self.exponents, &other.ids, &other.exponents);
        let (n1, n2) = (self.dim(), other.dim());
        let (h1, h2) = (self.num_dependent(), other.num_dependent());
        let mut g = DMatrix::zeros(n1 + n2, h1 + h2);
        g.view_mut((0, 0), (n1, h1)).copy_from(&self.dependent);
        g.view_mut((n1, h1), (n2, h2)).copy_from(&other.dependent);
        PolyZonotope::from_parts(
            vcat_vec(&self.center, &other.center),
            g,
            blkdiag(&self.independent, &other.independent),
            hcat_u32(&ea, &eb),
            ids,
        )
        .into_compact()
    }

    /// Quadratic map `{x | xᵢ = sᵀQ⁽ⁱ⁾s, s ∈ PZ}` (thesis Def. 2.14, [61, Prop. 12]). Exact when
    /// there are no independent generators; otherwise the terms involving independent factors are
    /// enclosed by zonotope maps and added as independent generators (spec §6.6 item 7).
    pub fn quad_map(&self, q: &[DMatrix<f64>]) -> SetResult<PolyZonotope> {
        for qi in q {
            check_dim("quad_map (rows)", self.dim(), qi.nrows())?;
            check_dim("quad_map (columns)", self.dim(), qi.ncols())?;
        }
        self.quad_map_impl(None, q)
    }

    /// Mixed quadratic map `{x | xᵢ = aᵀQ⁽ⁱ⁾b, a ∈ self, b ∈ other}`; shared ids are the
    /// same factor (dependencies kept), independent parts enclosed as in [`Self::quad_map`].
    pub fn quad_map_mixed(
        &self,
        other: &PolyZonotope,
        q: &[DMatrix<f64>],
    ) -> SetResult<PolyZonotope> {
        for qi in q {
            check_dim("quad_map_mixed (rows)", self.dim(), qi.nrows())?;
            check_dim("quad_map_mixed (columns)", other.dim(), qi.ncols())?;
        }
        self.quad_map_impl(Some(other), q)
    }

    pub(super) fn quad_map_impl(
        &self,
        other: Option<&PolyZonotope>,
        q: &[DMatrix<f64>],
    ) -> SetResult<PolyZonotope> {
        if q.is_empty() {
            return Err(SetError::Invalid(
                "quad_map needs at least one matrix".into(),
            ));
        }
        for qi in q {
            check_finite("quad_map matrix", qi.iter())?;
        }
        let b = other.unwrap_or(self);
        let (ids, ea, eb) = if other.is_some() {
            merge_exponents(&self.ids, &self.exponents, &b.ids, &b.exponents)
        } else {
            (
                self.ids.clone(),
                self.exponents.clone(),
                self.exponents.clone(),
            )
        };
        let p = ids.len();
        let ga = hcat(
            &DMatrix::from_column_slice(self.dim(), 1, self.center.as_slice()),
            &self.dependent,
        );
        let gb = hcat(
            &DMatrix::from_column_slice(b.dim(), 1, b.center.as_slice()),
            &b.dependent,
        );
        let hat_a = hcat_u32(&DMatrix::zeros(p, 1), &ea);
        let hat_b = hcat_u32(&DMatrix::zeros(p, 1), &eb);
        let (ma, mb) = (ga.ncols(), gb.ncols());
        let pairs: Vec<(usize, usize)> = if other.is_none() {
            (0..ma).flat_map(|j| (j..ma).map(move |k| (j, k))).collect()
        } else {
            (0..ma).flat_map(|j| (0..mb).map(move |k| (j, k))).collect()
        };
        let mut g = DMatrix::zeros(q.len(), pairs.len());
        for (i, qi) in q.iter().enumerate() {
            if qi.iter().all(|&v| v == 0.0) {
                continue;
            }
            let m = sandwich(&ga, qi, &gb);
            for (col, &(j, k)) in pairs.iter().enumerate() {
                g[(i, col)] = if other.is_none() && j != k {
                    m[(j, k)] + m[(k, j)]
                } else {
                    m[(j, k)]
                };
            }
        }
        let e = DMatrix::from_fn(p, pairs.len(), |r, col| {
            let (j, k) = pairs[col];
            // Saturating: callers bound degrees (see `limit_degree`); never wrap around.
            hat_a[(r, j)].saturating_add(hat_b[(r, k)])
        });
        let mut out = PolyZonotope::from_parts(
            DVector::zeros(q.len()),
            g,
            DMatrix::zeros(q.len(), 0),
            e,
            ids,
        );
        // Terms with independent factors: enclosures.
        let za_dep = self.dependent_part_zonotope();
        let zb_dep = b.dependent_part_zonotope();
        let za_ind = self.independent_part_zonotope();
        let zb_ind = b.independent_part_zonotope();
        let mut extra: Vec<Zonotope> = Vec::new();
        if other.is_none() {
            if self.num_independent() > 0 {
                let sym: Vec<DMatrix<f64>> = q.iter().map(|qi| qi + qi.transpose()).collect();
                extra.push(za_dep.quad_map_mixed(&za_ind, &sym)?);
                extra.push(za_ind.quad_map(q)?);
            }
        } else {
            if b.num_independent() > 0 {
                extra.push(za_dep.quad_map_mixed(&zb_ind, q)?);
            }
            if self.num_independent() > 0 {
                extra.push(za_ind.quad_map_mixed(&zb_dep, q)?);
                if b.num_independent() > 0 {
                    extra.push(za_ind.quad_map_mixed(&zb_ind, q)?);
                }
            }
        }
        for z in extra {
            out = out.minkowski_sum_zonotope(&z)?;
        }
        Ok(out.into_compact())
    }

    /// Zonotope enclosure of the dependent part `{c + Σ G α^E}` (Prop. 4.4 without G_I).
    pub(super) fn dependent_part_zonotope(&self) -> Zonotope {
        let mut d = self.clone();
        d.independent = DMatrix::zeros(self.dim(), 0);
        d.to_zonotope()
    }

    pub(super) fn independent_part_zonotope(&self) -> Zonotope {
        Zonotope::from_parts_unchecked(DVector::zeros(self.dim()), self.independent.clone())
    }
}
