//! The payload at the tool and the reachable workspace it leaves, off the loop: the bound
//! `PUT /api/payload` checks against, the parts a change hands the loop and the planner, and the
//! workspaces computed so far (one per payload, kept with their JSON, so `GET /api/workspace`
//! only copies bytes).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use pneumarm::config::ArmConfig;
use pneumarm::limits::max_payload_kg;
use pneumarm::nominal::NominalModel;
use pneumarm::protocol::WorkspaceAnswer;
use pneumarm::workspace::{Region, WorkspaceError, WorkspaceOptions, for_arm};

use super::PayloadChange;
use super::controller::Controllers;

/// The heaviest payload the bound is searched up to, kg.
const SEARCH_KG: f64 = 50.0;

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
    workspaces: Mutex<HashMap<u64, Arc<Workspace>>>,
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
            workspaces: Mutex::new(HashMap::new()),
            change: tokio::sync::Mutex::new(()),
        }
    }

    /// The largest payload accepted, kg.
    pub fn max_kg(&self) -> f64 {
        self.max_kg
    }

    /// The workspace for `payload_kg`, from the cache or computed now (up to a second: call it off
    /// the async threads).
    pub fn workspace(&self, payload_kg: f64) -> Result<Arc<Workspace>, WorkspaceError> {
        let key = payload_kg.to_bits();
        if let Some(w) = self
            .workspaces
            .lock()
            .ok()
            .and_then(|m| m.get(&key).cloned())
        {
            return Ok(w);
        }
        let region = for_arm(&self.cfg, payload_kg, &WorkspaceOptions::default())?;
        let answer = WorkspaceAnswer {
            payload_kg,
            polygons: region.polygons.clone(),
            area_m2: region.area_m2,
        };
        let json = serde_json::to_string(&answer).unwrap_or_default();
        let w = Arc::new(Workspace { region, json });
        if let Ok(mut m) = self.workspaces.lock() {
            m.insert(key, w.clone());
        }
        Ok(w)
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
