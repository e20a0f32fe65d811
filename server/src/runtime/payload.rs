//! The payload at the tool and the reachable workspace it leaves, off the loop: the bound
//! `PUT /api/payload` checks against, the parts a change hands the loop and the planner, and the
//! workspaces computed so far (one per payload, kept with their JSON, so `GET /api/workspace`
//! only copies bytes).

use std::sync::{Arc, Mutex, OnceLock};

use pneumarm::config::ArmConfig;
use pneumarm::limits::max_payload_kg;
use pneumarm::nominal::NominalModel;
use pneumarm::protocol::WorkspaceAnswer;
use pneumarm::workspace::{Region, WorkspaceError, WorkspaceOptions, for_arm};

use super::PayloadChange;
use super::controller::Controllers;

/// The heaviest payload the bound is searched up to, kg.
const SEARCH_KG: f64 = 50.0;

/// Workspaces kept (the most recently asked for): payloads are any number in range, so the cache
/// is bounded.
const CACHED_PAYLOADS: usize = 8;

/// One payload's workspace, computed once: a caller that asks while it is being computed waits
/// for that computation instead of starting another.
type Cell = Arc<OnceLock<Result<Arc<Workspace>, WorkspaceError>>>;

/// One computed workspace.
#[derive(Debug)]
pub struct Workspace {
    /// The region (goals are clamped into it).
    pub region: Region,
    /// `GET /api/workspace`'s answer, encoded once.
    pub json: String,
}

/// Payload bound, change parts and the workspace cache of one arm.
pub struct Payloads {
    cfg: ArmConfig,
    max_kg: f64,
    model_controllers: bool,
    /// Most recently asked for last, keyed by the payload's bits.
    workspaces: Mutex<Vec<(u64, Cell)>>,
    /// Held while a change is built and applied: changes happen one at a time.
    pub change: tokio::sync::Mutex<()>,
}

impl std::fmt::Debug for Payloads {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Payloads")
            .field("max_kg", &self.max_kg)
            .finish_non_exhaustive()
    }
}

impl Payloads {
    /// For the arm of `cfg`; `model_controllers`: whether the loop runs the model-based
    /// controllers (they carry the payload in their nominal model and are rebuilt on a change).
    pub fn new(cfg: &ArmConfig, model_controllers: bool) -> Self {
        Self {
            max_kg: max_payload_kg(cfg, SEARCH_KG),
            cfg: cfg.clone(),
            model_controllers,
            workspaces: Mutex::new(Vec::new()),
            change: tokio::sync::Mutex::new(()),
        }
    }

    /// The largest payload accepted, kg.
    pub fn max_kg(&self) -> f64 {
        self.max_kg
    }

    /// The workspace for `payload_kg`, from the cache or computed now (up to a second: call it off
    /// the async threads). Concurrent callers for one payload share one computation.
    pub fn workspace(&self, payload_kg: f64) -> Result<Arc<Workspace>, WorkspaceError> {
        let cell = self.cell(payload_kg.to_bits());
        cell.get_or_init(|| {
            let region = for_arm(&self.cfg, payload_kg, &WorkspaceOptions::default())?;
            let answer = WorkspaceAnswer {
                payload_kg,
                polygons: region.polygons.clone(),
                area_m2: region.area_m2,
            };
            let json = serde_json::to_string(&answer).unwrap_or_default();
            Ok(Arc::new(Workspace { region, json }))
        })
        .clone()
    }

    /// The cache cell of `key`, made most recent (created if new; the least recent dropped past
    /// [`CACHED_PAYLOADS`]).
    fn cell(&self, key: u64) -> Cell {
        let Ok(mut cells) = self.workspaces.lock() else {
            // A poisoned cache only loses the caching.
            return Cell::default();
        };
        let cell = match cells.iter().position(|(k, _)| *k == key) {
            Some(i) => cells.remove(i).1,
            None => Cell::default(),
        };
        cells.push((key, cell.clone()));
        if cells.len() > CACHED_PAYLOADS {
            cells.remove(0);
        }
        cell
    }

    /// Builds what carrying `payload_kg` changes: the nominal model (the planner's and the
    /// loop's current limits), for the model-based controllers new controllers on it, and the
    /// workspace (into the cache, so it is there when clients hear of it). Slow (fits and the
    /// workspace): off the async threads.
    pub fn build(&self, payload_kg: f64) -> Result<(Arc<NominalModel>, PayloadChange), String> {
        let mut cfg = self.cfg.clone();
        cfg.masses.payload_kg = payload_kg;
        let model = NominalModel::from_config(&cfg).map_err(|e| e.to_string())?;
        let controllers = self
            .model_controllers
            .then(|| Controllers::for_arm(&cfg, model.clone()));
        self.workspace(payload_kg).map_err(|e| e.to_string())?;
        let change = PayloadChange {
            payload_kg,
            model: model.clone(),
            controllers,
        };
        Ok((Arc::new(model), change))
    }
}
