//! `reachsynth plot`: the drawing of a zonotope has exactly its polygon's vertices, every
//! sampled state lies in the drawn set of its time (plane and over-time views, in the figure
//! and in the SVG's pixels mapped back), the applied input sets hold the sampled inputs,
//! bad documents and settings give clear errors, PNG output has the figure's size.

use std::sync::OnceLock;

use nalgebra::{DMatrix, DVector};
use reachsynth::plot::{self, Figure, PlotDocument, PlotError, PlotSettings, Region, Shape, View};
use reachsynth::reach::{Algorithm, ReachOptions, ReachResult, TimedSet};
use reachsynth::sets::{Set, Zonotope};
use reachsynth::synth::problem::{ControllerDocument, SynthesisProblem, synthesize};

/// A small Van der Pol GSC controller (the set-up of `synth_cli`), synthesized once.
fn vanderpol() -> &'static ControllerDocument {
    static DOC: OnceLock<ControllerDocument> = OnceLock::new();
    DOC.get_or_init(|| {
        let p: SynthesisProblem = serde_json::from_value(serde_json::json!({
            "model": "vanderpol",
            "initial_set": {"type": "zonotope", "center": [1.4, 2.4],
                            "generators": [[0.2, 0], [0, 0.2]]},
            "input_set": {"type": "interval", "lower": [-2], "upper": [2]},
            "state_constraints": {"type": "interval", "lower": [-3, -3], "upper": [3, 3.1]},
            "final_set": {"type": "interval", "lower": [1.8, -0.3], "upper": [3.4, 1.6]},
            "target": [2.6, 0.6],
            "time_horizon": 0.5,
            "steps": 2,
            "substeps": 4,
            "algorithm": "gsc"
        }))
        .unwrap();
        let doc = synthesize(&p).unwrap();
        assert!(doc.checks.valid, "{:?}", doc.checks);
        doc
    })
}

fn reach_result(sets: Vec<(Vec<f64>, Set)>) -> ReachResult {
    ReachResult {
        time_interval_sets: sets
            .iter()
            .map(|(t, s)| TimedSet {
                t: t.clone(),
                set: s.clone(),
                interval_hull: Set::Interval(s.interval_hull().unwrap()),
            })
            .collect(),
        time_point_sets: Vec::new(),
        stats: reachsynth::reach::problem::ReachStats {
            algorithm: Algorithm::Linear,
            steps: sets.len(),
            time_step: 0.1,
            seconds: 0.0,
            max_generators: 3,
        },
        options: ReachOptions::default(),
    }
}

fn settings(view: View) -> PlotSettings {
    PlotSettings {
        view,
        ..PlotSettings::default()
    }
}

fn layer<'a>(fig: &'a Figure, id: &str) -> &'a plot::Layer {
    fig.layers
        .iter()
        .find(|l| l.id == id)
        .unwrap_or_else(|| panic!("no layer {id}"))
}

/// Time interval `[t0, t1]` of an item's `data-t`.
fn item_time(item: &plot::Item) -> [f64; 2] {
    let t = &item.data.iter().find(|(k, _)| *k == "t").unwrap().1;
    let v: Vec<f64> = t.split(' ').map(|x| x.parse().unwrap()).collect();
    [v[0], *v.last().unwrap()]
}

/// The SVG's `<path>`s per layer, in data coordinates (mapped back from pixels), with their
/// `data-t`, plus the pixel-to-data scale (data units per pixel, x and y).
struct SvgPath {
    layer: String,
    t: Option<[f64; 2]>,
    polygons: Vec<Vec<[f64; 2]>>,
    times: Option<Vec<f64>>,
}

struct ParsedSvg {
    paths: Vec<SvgPath>,
    per_pixel: [f64; 2],
}

fn parse_svg(svg: &str) -> ParsedSvg {
    let doc = roxmltree::Document::parse(svg).expect("well-formed SVG");
    let root = doc.root_element();
    let nums = |name: &str| -> Vec<f64> {
        root.attribute(name)
            .unwrap_or_else(|| panic!("no {name}"))
            .split(' ')
            .map(|v| v.parse().unwrap())
            .collect()
    };
    let (xr, yr, area) = (
        nums("data-x-range"),
        nums("data-y-range"),
        nums("data-plot-area"),
    );
    let to_data = |px: f64, py: f64| {
        [
            xr[0] + (px - area[0]) / area[2] * (xr[1] - xr[0]),
            yr[1] - (py - area[1]) / area[3] * (yr[1] - yr[0]),
        ]
    };
    let mut paths = Vec::new();
    for node in doc.descendants().filter(|n| n.has_tag_name("path")) {
        let layer = node
            .ancestors()
            .find_map(|a| a.attribute("data-layer"))
            .unwrap_or("")
            .to_string();
        let t = node.attribute("data-t").map(|t| {
            let v: Vec<f64> = t.split(' ').map(|x| x.parse().unwrap()).collect();
            [v[0], *v.last().unwrap()]
        });
        let times = node
            .attribute("data-times")
            .map(|t| t.split(' ').map(|x| x.parse().unwrap()).collect());
        let mut polys: Vec<Vec<[f64; 2]>> = Vec::new();
        let tokens: Vec<&str> = node.attribute("d").unwrap().split(' ').collect();
        let mut i = 0;
        while i < tokens.len() {
            let tok = tokens[i];
            if tok == "Z" {
                i += 1;
                continue;
            }
            if let Some(x) = tok.strip_prefix('M') {
                polys.push(Vec::new());
                let y: f64 = tokens[i + 1].parse().unwrap();
                polys
                    .last_mut()
                    .unwrap()
                    .push(to_data(x.parse().unwrap(), y));
            } else if let Some(x) = tok.strip_prefix('L') {
                let y: f64 = tokens[i + 1].parse().unwrap();
                polys
                    .last_mut()
                    .unwrap()
                    .push(to_data(x.parse().unwrap(), y));
            } else if tok == "l0" {
                // A point's zero-length segment.
            } else {
                panic!("unexpected path token {tok}");
            }
            i += 2;
        }
        paths.push(SvgPath {
            layer,
            t,
            polygons: polys,
            times,
        });
    }
    ParsedSvg {
        paths,
        per_pixel: [(xr[1] - xr[0]) / area[2], (yr[1] - yr[0]) / area[3]],
    }
}

/// Thesis-style hand computation: `⟨(1, 2), [(1, 0), (0, 1), (1, 1)]⟩` is the hexagon with
/// vertices (−1, 0), (1, 0), (3, 2), (3, 4), (1, 4), (−1, 2). Embedded in 20 dimensions and
/// drawn on coordinates (3, 17), the SVG path has exactly these six vertices.
#[test]
fn a_zonotope_is_drawn_as_its_exact_polygon_even_in_20_dimensions() {
    let n = 20;
    let mut c = DVector::zeros(n);
    c[3] = 1.0;
    c[17] = 2.0;
    let mut g = DMatrix::zeros(n, 4);
    g[(3, 0)] = 1.0;
    g[(17, 1)] = 1.0;
    g[(3, 2)] = 1.0;
    g[(17, 2)] = 1.0;
    g[(5, 3)] = 7.0; // another coordinate: invisible on (3, 17)
    let z = Set::Zonotope(Zonotope::new(c, g).unwrap());
    let doc = PlotDocument::Reach(Box::new(reach_result(vec![(vec![0.0, 0.1], z)])));
    let fig = plot::figure(&doc, &settings(View::Plane { dims: (3, 17) })).unwrap();
    assert_eq!(fig.x_label, "x3");
    assert_eq!(fig.y_label, "x17");
    let expected = [
        [-1.0, 0.0],
        [1.0, 0.0],
        [3.0, 2.0],
        [3.0, 4.0],
        [1.0, 4.0],
        [-1.0, 2.0],
    ];
    let Shape::Region(region) = &layer(&fig, "time-interval-sets").items[0].shape else {
        panic!("not a region")
    };
    assert_eq!(region.polygons.len(), 1);
    let poly = &region.polygons[0];
    assert_eq!(poly.len(), 6, "{poly:?}");
    let start = poly.iter().position(|p| *p == [-1.0, 0.0]).unwrap();
    for (k, e) in expected.iter().enumerate() {
        let p = poly[(start + k) % 6];
        assert!(
            (p[0] - e[0]).abs() < 1e-12 && (p[1] - e[1]).abs() < 1e-12,
            "{poly:?}"
        );
    }
    let svg = fig.to_svg();
    let parsed = parse_svg(&svg);
    let sets: Vec<_> = parsed
        .paths
        .iter()
        .filter(|p| p.layer == "time-interval-sets")
        .collect();
    assert_eq!(sets.len(), 1);
    assert_eq!(sets[0].t, Some([0.0, 0.1]));
    let drawn = &sets[0].polygons[0];
    assert_eq!(drawn.len(), 6);
    // Pixel coordinates have three decimals: 0.0005 px of rounding.
    let tol = [parsed.per_pixel[0] * 1e-3, parsed.per_pixel[1] * 1e-3];
    for (k, e) in expected.iter().enumerate() {
        let p = drawn[(start + k) % 6];
        assert!(
            (p[0] - e[0]).abs() <= tol[0] && (p[1] - e[1]).abs() <= tol[1],
            "{drawn:?}"
        );
    }
}

/// Every sampled state of a closed-loop run (DOPRI5, the `verify` simulation) lies in the drawn
/// region of a time-interval set whose interval contains its time; likewise in the over-time
/// view; and the SVG's paths, mapped back from pixels, still contain them within the rounding.
#[test]
fn sampled_states_lie_in_the_drawn_sets_of_their_time() {
    let doc = PlotDocument::Controller(Box::new(vanderpol().clone()));
    let mut s = settings(View::Plane { dims: (0, 1) });
    s.samples = 25;
    let fig = plot::figure(&doc, &s).unwrap();
    assert_eq!(fig.x_label, "x1");
    let sets = layer(&fig, "time-interval-sets");
    assert_eq!(sets.items.len(), vanderpol().time_interval_sets.len());
    let regions: Vec<([f64; 2], &Region)> = sets
        .items
        .iter()
        .map(|it| match &it.shape {
            Shape::Region(r) => (item_time(it), r),
            _ => panic!("not a region"),
        })
        .collect();
    let samples = layer(&fig, "samples");
    assert_eq!(samples.items.len(), 25);
    let mut checked = 0;
    for item in &samples.items {
        let Shape::Line(points) = &item.shape else {
            panic!("not a line")
        };
        let times: Vec<f64> = item
            .data
            .iter()
            .find(|(k, _)| *k == "times")
            .unwrap()
            .1
            .split(' ')
            .map(|t| t.parse().unwrap())
            .collect();
        assert_eq!(times.len(), points.len());
        for (t, p) in times.iter().zip(points) {
            let inside = regions
                .iter()
                .any(|([a, b], r)| *a <= t + 1e-12 && *t <= b + 1e-12 && r.contains(*p, 1e-9));
            assert!(
                inside,
                "x({t}) = {p:?} is outside every drawn set of its time"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 25 * 2 * 25);
    // The same in the SVG's pixels.
    let parsed = parse_svg(&fig.to_svg());
    let tol = parsed.per_pixel[0].max(parsed.per_pixel[1]) * 2e-3;
    let drawn: Vec<_> = parsed
        .paths
        .iter()
        .filter(|p| p.layer == "time-interval-sets")
        .collect();
    assert_eq!(drawn.len(), vanderpol().time_interval_sets.len());
    for line in parsed.paths.iter().filter(|p| p.layer == "samples") {
        let (points, times) = (&line.polygons[0], line.times.as_ref().unwrap());
        for (t, p) in times.iter().zip(points) {
            let inside = drawn.iter().any(|path| {
                let [a, b] = path.t.unwrap();
                a <= t + 1e-12
                    && *t <= b + 1e-12
                    && Region {
                        polygons: path.polygons.clone(),
                    }
                    .contains(*p, tol)
            });
            if !inside {
                panic!("pixel point {p:?} of x({t}) outside (tol {tol})");
            }
        }
    }
    // Over time: x2(t) inside the band of its time.
    s.view = View::OverTime { dim: 1 };
    let fig = plot::figure(&doc, &s).unwrap();
    let bands: Vec<([f64; 2], &Region)> = layer(&fig, "time-interval-sets")
        .items
        .iter()
        .map(|it| match &it.shape {
            Shape::Region(r) => (item_time(it), r),
            _ => panic!(),
        })
        .collect();
    for item in &layer(&fig, "samples").items {
        let Shape::Line(points) = &item.shape else {
            panic!()
        };
        for p in points {
            assert!(
                bands.iter().any(|([a, b], r)| *a <= p[0] + 1e-12
                    && p[0] <= b + 1e-12
                    && r.contains(*p, 1e-9)),
                "{p:?}"
            );
        }
    }
    assert_eq!(fig.y_label, "x2");
}

/// The input view: every sampled input lies in the drawn applied-input set of its substep,
/// and that set lies in U (the controller is valid).
#[test]
fn sampled_inputs_lie_in_the_applied_input_sets_inside_u() {
    let doc = PlotDocument::Controller(Box::new(vanderpol().clone()));
    let mut s = settings(View::Inputs { input: 0 });
    s.samples = 30;
    let fig = plot::figure(&doc, &s).unwrap();
    let applied = layer(&fig, "applied-input-sets");
    assert_eq!(applied.items.len(), 2 * 4);
    let boxes: Vec<([f64; 2], [f64; 2])> = applied
        .items
        .iter()
        .map(|it| {
            let Shape::Region(r) = &it.shape else {
                panic!()
            };
            let b = r.bounds().unwrap();
            (b.x, b.y)
        })
        .collect();
    for (_, [lo, hi]) in &boxes {
        assert!(
            -2.0 - 1e-9 <= *lo && *hi <= 2.0 + 1e-9,
            "[{lo}, {hi}] not in U"
        );
        assert!(hi > lo);
    }
    let mut n = 0;
    for item in &layer(&fig, "sampled-inputs").items {
        let Shape::Points(points) = &item.shape else {
            panic!()
        };
        for p in points {
            let ok = boxes.iter().any(|([a, b], [lo, hi])| {
                *a <= p[0] && p[0] <= *b && *lo - 1e-9 <= p[1] && p[1] <= hi + 1e-9
            });
            assert!(
                ok,
                "sampled input {p:?} outside the applied set of its substep"
            );
            n += 1;
        }
    }
    assert_eq!(n, 30 * 8);
    assert_eq!(fig.y_label, "u");
}

#[test]
fn bad_documents_and_settings_are_named() {
    let one_d = PlotDocument::Reach(Box::new(reach_result(vec![(
        vec![0.0, 0.1],
        Set::Zonotope(Zonotope::from_columns(&[1.0], &[&[0.5]]).unwrap()),
    )])));
    let e = plot::figure(&one_d, &settings(View::Plane { dims: (0, 1) })).unwrap_err();
    assert!(matches!(e, PlotError::Settings(_)), "{e}");
    assert!(e.to_string().contains("a plane needs two"), "{e}");
    // The over-time view of the 1-D set works.
    assert!(plot::figure(&one_d, &settings(View::OverTime { dim: 0 })).is_ok());
    let doc = PlotDocument::Controller(Box::new(vanderpol().clone()));
    for (view, needle) in [
        (View::Plane { dims: (0, 2) }, "dims: 0,2"),
        (View::Plane { dims: (1, 1) }, "dims: 1,1"),
        (View::OverTime { dim: 2 }, "over-time: coordinate 2"),
        (View::Inputs { input: 1 }, "inputs: input 1"),
    ] {
        let e = plot::figure(&doc, &settings(view)).unwrap_err().to_string();
        assert!(e.contains(needle), "{e}");
    }
    let empty = PlotDocument::Reach(Box::new(reach_result(Vec::new())));
    let e = plot::figure(&empty, &settings(View::OverTime { dim: 0 })).unwrap_err();
    assert!(matches!(e, PlotError::Empty(_)), "{e}");
    let mut s = settings(View::Plane { dims: (0, 1) });
    s.samples = 3;
    let e = plot::figure(&one_d, &s).unwrap_err().to_string();
    assert!(e.contains("samples"), "{e}");
    for (text, needle) in [
        ("[1, 2]", "expected a JSON object"),
        ("{\"format\": \"other\"}", "format"),
        ("{\"a\": 1}", "not a controller document"),
        (
            "{\"format\": \"reachsynth-controller\", \"version\": 1}",
            "controller document: ",
        ),
        (
            "{\"time_interval_sets\": [{\"t\": [0]}], \"stats\": {}}",
            "reachability result: stats: missing field",
        ),
        ("not json", "not JSON"),
    ] {
        let e = PlotDocument::from_json(text).unwrap_err().to_string();
        assert!(e.contains(needle), "{text}: {e}");
    }
}

/// The CLI writes SVG and PNG of the figure's size; the PNG's pixel at the zonotope's centre
/// has the set's colour, a pixel far outside is white.
#[test]
fn the_cli_writes_svg_and_png() {
    let dir = std::env::temp_dir().join(format!("reachsynth-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let doc = dir.join("controller.json");
    std::fs::write(&doc, serde_json::to_string(vanderpol()).unwrap()).unwrap();
    let bin = env!("CARGO_BIN_EXE_reachsynth");
    let out = std::process::Command::new(bin)
        .args(["plot", doc.to_str().unwrap(), "--samples", "5"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let svg = String::from_utf8(out.stdout).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("data-layer=\"samples\""));
    let png = dir.join("over_time.png");
    let out = std::process::Command::new(bin)
        .args([
            "plot",
            doc.to_str().unwrap(),
            "--over-time",
            "0",
            "--width",
            "640",
        ])
        .args(["--height", "400", "--out", png.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let pixmap = resvg::tiny_skia::Pixmap::decode_png(&bytes).unwrap();
    assert_eq!((pixmap.width(), pixmap.height()), (640, 400));
    // The top-left corner is the white background; somewhere in the plot area a set is drawn.
    let px = |x: u32, y: u32| pixmap.pixel(x, y).unwrap();
    assert_eq!(px(2, 2).red(), 255);
    let coloured = (100..400)
        .flat_map(|x| (60..340).map(move |y| (x, y)))
        .filter(|&(x, y)| {
            let p = px(x, y);
            p.red() < 200 && p.green() < 200
        })
        .count();
    assert!(coloured > 1000, "{coloured} coloured pixels");
    let out = std::process::Command::new(bin)
        .args(["plot", doc.to_str().unwrap(), "--dims", "0,7"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("dims: 0,7"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::remove_dir_all(&dir).ok();
}
