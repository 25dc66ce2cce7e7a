//! `reachsynth plot`: a document drawn as SVG or PNG (api/plot.md).

use super::args::PlotArgs;
use super::{CliError, read_input};

/// `reachsynth plot`: the figure on stdout (SVG) or in `out` (`.png`: PNG).
pub(super) fn plot(a: PlotArgs) -> Result<String, CliError> {
    let PlotArgs {
        document,
        request,
        library,
        time,
        dims,
        over_time,
        input,
        samples,
        seed,
        splits,
        width,
        height,
        title,
        out,
    } = a;
    use crate::plot::{PlotDocument, PlotSettings, View};
    let text = read_input(&document).map_err(|e| CliError::file(document.as_path(), e))?;
    let doc = match &request {
        Some(r) => {
            let req = read_input(r).map_err(|e| CliError::file(r.as_path(), e))?;
            let lib = match &library {
                Some(l) => Some(read_input(l).map_err(|e| CliError::file(l.as_path(), e))?),
                None => None,
            };
            PlotDocument::plan_from_json(&text, &req, lib.as_deref())
        }
        None => PlotDocument::from_json(&text),
    }
    .map_err(|e| CliError::file(document.as_path(), e))?;
    let view = match (dims, over_time, input) {
        (_, Some(dim), _) => View::OverTime { dim },
        (_, _, Some(input)) => View::Inputs { input },
        (Some(d), _, _) if d.len() == 2 => View::Plane { dims: (d[0], d[1]) },
        (Some(d), _, _) => {
            return Err(CliError::Usage(format!(
                "--dims: two coordinates i,j, not {} value(s)",
                d.len()
            )));
        }
        (None, None, None) => View::Plane { dims: (0, 1) },
    };
    let settings = PlotSettings {
        view,
        samples,
        seed,
        splits,
        width,
        height,
        title,
        time,
    };
    let fig = crate::plot::figure(&doc, &settings).map_err(CliError::failed)?;
    match out {
        Some(path)
            if path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("png")) =>
        {
            #[cfg(feature = "png")]
            {
                let png = crate::plot::render::png(&fig).map_err(CliError::failed)?;
                std::fs::write(&path, png).map_err(|e| CliError::file(path.as_path(), e))?;
                Ok(format!("wrote {}", path.display()))
            }
            #[cfg(not(feature = "png"))]
            {
                Err(CliError::file(
                    &path,
                    "PNG needs the `png` cargo feature (write .svg)",
                ))
            }
        }
        Some(path) => {
            std::fs::write(&path, fig.to_svg()).map_err(|e| CliError::file(path.as_path(), e))?;
            Ok(format!("wrote {}", path.display()))
        }
        None => Ok(fig.to_svg().trim_end().to_string()),
    }
}
