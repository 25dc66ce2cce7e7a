//! Writing a reachability result's JSON fast: the document `serde_json::to_writer` would write,
//! byte for byte, with the sets formatted on several threads and written in bounded blocks.
//!
//! A 16-tank run (`examples/reach/tank16_cora.json`) writes 201 sets of 800 generators, 55 MB
//! of numbers; formatting them costs about as much as computing them, so it is split over the
//! cores, and no copy of the whole document is built in memory.

use std::io::{self, Write};

use serde::Serialize;

use super::problem::{ReachResult, TimedSet};

/// Sets one thread formats into one buffer before the buffers are written in order.
const SETS_PER_BLOCK: usize = 8;

impl ReachResult {
    /// Writes the result as compact JSON to `to`, exactly the bytes of
    /// `serde_json::to_writer(to, self)`, formatting the sets on up to `threads` threads
    /// (at least one). Memory beyond the result: `threads × SETS_PER_BLOCK` formatted sets.
    pub fn write_json(&self, mut to: impl Write, threads: usize) -> io::Result<()> {
        let threads = threads.max(1);
        to.write_all(b"{\"time_interval_sets\":")?;
        write_sets(&mut to, &self.time_interval_sets, threads)?;
        to.write_all(b",\"time_point_sets\":")?;
        write_sets(&mut to, &self.time_point_sets, threads)?;
        to.write_all(b",\"stats\":")?;
        serde_json::to_writer(&mut to, &self.stats)?;
        to.write_all(b",\"options\":")?;
        serde_json::to_writer(&mut to, &self.options)?;
        to.write_all(b"}")
    }
}

/// One JSON array of sets: blocks of [`SETS_PER_BLOCK`] formatted side by side, `threads` at a
/// time, and written in their order.
fn write_sets(to: &mut impl Write, sets: &[TimedSet], threads: usize) -> io::Result<()> {
    to.write_all(b"[")?;
    let blocks: Vec<&[TimedSet]> = sets.chunks(SETS_PER_BLOCK).collect();
    let mut first = true;
    for round in blocks.chunks(threads) {
        let formatted: Vec<Vec<u8>> = if round.len() == 1 {
            vec![format_block(round[0])?]
        } else {
            std::thread::scope(|scope| {
                let others: Vec<_> = round[1..]
                    .iter()
                    .map(|block| scope.spawn(move || format_block(block)))
                    .collect();
                let mut out = vec![format_block(round[0])?];
                for handle in others {
                    out.push(handle.join().expect("formatting a set does not panic")?);
                }
                Ok::<_, io::Error>(out)
            })?
        };
        for block in formatted {
            if !first {
                to.write_all(b",")?;
            }
            first = false;
            to.write_all(&block)?;
        }
    }
    to.write_all(b"]")
}

/// The sets of one block, comma-separated, as `serde_json` formats each.
fn format_block(block: &[TimedSet]) -> io::Result<Vec<u8>> {
    let mut buf = Vec::with_capacity(block.iter().map(text_size_bound).sum());
    for (i, set) in block.iter().enumerate() {
        if i > 0 {
            buf.push(b',');
        }
        set.serialize(&mut serde_json::Serializer::new(&mut buf))?;
    }
    Ok(buf)
}

/// Bytes that hold the text of `set` in nearly every case (so the buffer is not regrown and
/// copied): 25 per number, the longest `f64` serde_json writes with its comma
/// (`-1.2345678901234567e-308,`), plus 64 per set and per generator for keys and brackets.
fn text_size_bound(set: &TimedSet) -> usize {
    let numbers = |s: &crate::sets::Set| match s {
        crate::sets::Set::Interval(b) => 2 * b.dim() + 2,
        crate::sets::Set::Zonotope(z) => (z.num_generators() + 1) * (z.dim() + 3),
        crate::sets::Set::PolyZonotope(p) => {
            (p.num_dependent() + p.num_independent() + 1) * (p.dim() + p.ids().len() + 3)
        }
        crate::sets::Set::HPolytope(h) => h.num_constraints() * (h.dim() + 4),
        crate::sets::Set::Ellipsoid(e) => (e.dim() + 1) * (e.dim() + 3),
    };
    64 + 25 * (set.t.len() + numbers(&set.set) + numbers(&set.interval_hull))
}

#[cfg(test)]
mod tests {
    use crate::reach::{ReachProblem, reach};

    /// The writer's bytes are `serde_json`'s for zonotope and polynomial-zonotope results, on
    /// one to three threads (and zero, read as one), with set counts that do and do not fill the
    /// last block of `SETS_PER_BLOCK = 8`.
    #[test]
    fn writes_the_bytes_serde_json_writes() {
        for (algorithm, horizon) in [("lin", 1.0), ("poly", 0.35), ("lin", 1.6)] {
            let p: ReachProblem = serde_json::from_value(serde_json::json!({
                "model": "vanderpol",
                "initial_set": {"type": "interval", "lower": [1.3, 2.3], "upper": [1.5, 2.5]},
                "input_set": {"type": "interval", "lower": [-0.1], "upper": [0.1]},
                "time_horizon": horizon,
                "options": {"algorithm": algorithm, "time_step": 0.05}
            }))
            .unwrap();
            let r = reach(&p).unwrap();
            // 20, 7 and 32 time-interval sets: the last block part-filled, one block short of
            // full, and every block full.
            assert_eq!(
                r.time_interval_sets.len(),
                (horizon / 0.05f64).round() as usize
            );
            let expected = serde_json::to_vec(&r).unwrap();
            for threads in [0, 1, 2, 3] {
                let mut got = Vec::new();
                r.write_json(&mut got, threads).unwrap();
                assert_eq!(
                    String::from_utf8(got).unwrap(),
                    String::from_utf8(expected.clone()).unwrap(),
                    "{algorithm}, {threads} threads"
                );
            }
        }
    }
}
