//! `pneumarm workspace`: the reachable workspace of an arm under a payload (docs/limits.md, "The
//! reachable workspace"): a summary, the JSON of `GET /api/workspace` (`--json`), or an SVG of the
//! region (`--svg FILE`).

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::Args;
use pneumarm::config::ArmConfig;
use pneumarm::limits::max_payload_kg;
use pneumarm::protocol::WorkspaceAnswer;
use pneumarm::workspace::{Region, WorkspaceOptions, for_arm};

use super::error::CliError;

/// The heaviest payload the bound is searched up to, kg.
const SEARCH_KG: f64 = 50.0;

/// Arguments of `pneumarm workspace`.
#[derive(Debug, Args)]
pub struct WorkspaceArgs {
    /// Arm config (TOML); default: the built-in copy of assets/arm.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Payload at the tool, kg (0 ..= the arm's largest); default: the config's.
    #[arg(long = "payload-kg", value_name = "M", allow_hyphen_values = true)]
    pub payload_kg: Option<f64>,
    /// Print the JSON of `GET /api/workspace` instead of a summary.
    #[arg(long, conflicts_with = "svg")]
    pub json: bool,
    /// Write the region as SVG to FILE.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
}

/// `cfg` carrying `payload_kg` (if given), checked against the arm's largest payload (exit 2
/// naming `max_kg` otherwise).
pub fn with_payload(mut cfg: ArmConfig, payload_kg: Option<f64>) -> Result<ArmConfig, CliError> {
    if let Some(kg) = payload_kg {
        let max_kg = max_payload_kg(&cfg, SEARCH_KG);
        if !(kg.is_finite() && (0.0..=max_kg).contains(&kg)) {
            return Err(CliError::usage(format!(
                "--payload-kg {kg}: must be in [0, max_kg = {max_kg}] kg"
            )));
        }
        cfg.masses.payload_kg = kg;
    }
    Ok(cfg)
}

/// The region as an SVG drawing (1 px = 1 mm, y up), the base marked.
pub fn svg(region: &Region, reach_m: f64) -> String {
    let r = reach_m * 1e3;
    let mut path = String::new();
    for ring in &region.polygons {
        for (i, p) in ring.iter().enumerate() {
            let _ = write!(
                path,
                "{}{:.2},{:.2} ",
                if i == 0 { "M" } else { "L" },
                p[0] * 1e3,
                -p[1] * 1e3
            );
        }
        path.push_str("Z ");
    }
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"{:.0} {:.0} {:.0} {:.0}\">\n\
         <circle cx=\"0\" cy=\"0\" r=\"{r:.1}\" fill=\"none\" stroke=\"#999\" stroke-dasharray=\"4 4\"/>\n\
         <path d=\"{path}\" fill=\"#4a90d9\" fill-opacity=\"0.5\" fill-rule=\"evenodd\" stroke=\"#1f5fa8\"/>\n\
         <circle cx=\"0\" cy=\"0\" r=\"5\" fill=\"#333\"/>\n</svg>\n",
        -r - 10.0,
        -r - 10.0,
        2.0 * r + 20.0,
        2.0 * r + 20.0,
    )
}

/// Runs `pneumarm workspace`.
pub fn run(args: &WorkspaceArgs) -> Result<(), CliError> {
    let cfg = with_payload(
        super::config::load(args.config.as_deref())?,
        args.payload_kg,
    )?;
    let payload_kg = cfg.masses.payload_kg;
    let region = for_arm(&cfg, payload_kg, &WorkspaceOptions::default())
        .map_err(|e| CliError::usage(e.to_string()))?;
    if args.json {
        let answer = WorkspaceAnswer {
            payload_kg,
            polygons: region.polygons.clone(),
            area_m2: region.area_m2,
        };
        println!(
            "{}",
            serde_json::to_string(&answer).map_err(anyhow::Error::from)?
        );
        return Ok(());
    }
    if let Some(file) = &args.svg {
        let reach = cfg
            .chain()
            .map_err(|e| CliError::usage(e.to_string()))?
            .reach_m();
        std::fs::write(file, svg(&region, reach))
            .map_err(|e| CliError::Failed(anyhow::anyhow!("{}: {e}", file.display())))?;
    }
    let vertices: usize = region.polygons.iter().map(Vec::len).sum();
    println!(
        "payload {payload_kg} kg: area {:.4} m², {} ring(s), {vertices} vertices, perimeter {:.3} m",
        region.area_m2,
        region.polygons.len(),
        region.perimeter_m()
    );
    Ok(())
}
