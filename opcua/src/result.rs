//! Owns the mapping of a daemon result (docs/protocol.md "Result object") to OPC 40100-1:
//! the `ResultDataType` that `GetResultById` returns and `ResultReady` carries, its
//! `ResultState`, and its `ResultContent`: one string, the daemon's own JSON of the result
//! (every instance with part, pose in the camera frame, score, `visible` and `pickable`;
//! base pose and grasps when the daemon has a `[robot]` section; status and reason), so
//! that nothing is lost or converted twice. Also the bounded store of recent results with what their job asked.

use crate::types::{
    ConfigurationId, JobId, MeasId, PartId, ProcessingTimes, ProductId, RecipeIdExternal,
    RecipeIdInternal, ResultData, ResultId,
};
use dcspose_protocol::{Failure, Outcome, PoseResult};
use opcua::types::{DateTime, Variant};
use std::collections::VecDeque;

/// What a job started through this server asked for (echoed in its result).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JobMeta {
    /// `MeasId` given.
    pub meas_id: Option<MeasId>,
    /// `PartId` given.
    pub part_id: Option<PartId>,
    /// `RecipeId` given.
    pub recipe: Option<RecipeIdExternal>,
    /// `ProductId` given.
    pub product: Option<ProductId>,
}

/// `ResultStateDataType`: 1 Completed (the daemon's `ok` and `ng`: the content says
/// which), 3 Aborted (the daemon stopped or died first), 4 Failed (any other reason).
pub fn result_state(r: &PoseResult) -> i32 {
    match r.outcome {
        Outcome::Pose { .. } => 1,
        Outcome::Failed(Failure::ShuttingDown | Failure::Interrupted) => 3,
        Outcome::Failed(_) => 4,
    }
}

/// The daemon's JSON of the result, compact.
pub fn content(r: &PoseResult) -> String {
    serde_json::to_string(r).unwrap_or_default()
}

/// Unix milliseconds as an OPC UA time.
pub fn utc(ms: u64) -> DateTime {
    const UNIX_EPOCH_TICKS: i64 = 116_444_736_000_000_000;
    DateTime::from(UNIX_EPOCH_TICKS + (ms as i64).saturating_mul(10_000))
}

/// The result as `ResultDataType`; `config` names the daemon's estimator.
pub fn to_result_data(r: &PoseResult, meta: &JobMeta, config: &str) -> ResultData {
    let start = utc(r.time_ms);
    let end = utc(r.time_ms + u64::from(r.timings.total_us) / 1000);
    let part = r.part.as_deref().unwrap_or("");
    ResultData {
        result_id: ResultId {
            id: r.seq.to_string().into(),
        },
        has_transferable_data_on_file: None,
        is_partial: false,
        is_simulated: None,
        result_state: result_state(r),
        meas_id: meta.meas_id.clone(),
        part_id: meta.part_id.clone(),
        external_recipe_id: meta.recipe.clone(),
        internal_recipe_id: RecipeIdInternal::named(part),
        product_id: meta.product.clone(),
        external_configuration_id: None,
        internal_configuration_id: ConfigurationId::named(config),
        job_id: JobId {
            id: r.seq.to_string().into(),
        },
        creation_time: end,
        processing_times: Some(ProcessingTimes {
            start_time: start,
            end_time: end,
            acquisition_duration: Some(f64::from(r.timings.capture_us) / 1000.0),
            processing_duration: Some(f64::from(r.timings.estimate_us) / 1000.0),
        }),
        result_content: Some(Some(vec![Variant::from(content(r))])),
    }
}

/// Recent results and the jobs waiting for theirs, both bounded.
#[derive(Debug)]
pub struct Store {
    kept: usize,
    results: VecDeque<(PoseResult, JobMeta)>,
    jobs: VecDeque<(u64, JobMeta)>,
}

impl Store {
    /// Keeps at most `kept` results (and as many open jobs).
    pub fn new(kept: usize) -> Self {
        Self {
            kept: kept.max(1),
            results: VecDeque::new(),
            jobs: VecDeque::new(),
        }
    }

    /// A job started through this server.
    pub fn job(&mut self, seq: u64, meta: JobMeta) {
        if self.jobs.len() == self.kept {
            self.jobs.pop_front();
        }
        self.jobs.push_back((seq, meta));
    }

    /// A result came: stores it with its job's request (if it was one of this server's);
    /// returns that request and whether the job was this server's. A result already
    /// stored (the same number again, after a reconnect) returns `None`.
    pub fn result(&mut self, r: PoseResult) -> Option<(JobMeta, bool)> {
        if self.results.iter().any(|(o, _)| o.seq == r.seq) {
            return None;
        }
        let (meta, ours) = match self.jobs.iter().position(|(s, _)| *s == r.seq) {
            Some(i) => (self.jobs.remove(i).map(|j| j.1).unwrap_or_default(), true),
            None => (JobMeta::default(), false),
        };
        if self.results.len() == self.kept {
            self.results.pop_front();
        }
        self.results.push_back((r, meta.clone()));
        Some((meta, ours))
    }

    /// A stored result.
    pub fn get(&self, seq: u64) -> Option<&(PoseResult, JobMeta)> {
        self.results.iter().find(|(r, _)| r.seq == seq)
    }

    /// How many results and open jobs are held (both at most `kept`).
    pub fn len(&self) -> (usize, usize) {
        (self.results.len(), self.jobs.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcspose_protocol::{Source, TriggerRequest};

    fn failed(seq: u64, f: Failure) -> PoseResult {
        PoseResult::failed(
            seq,
            1_700_000_000_000,
            Source::Socket,
            &TriggerRequest::default(),
            f,
        )
    }

    #[test]
    fn states_times_and_content() {
        assert_eq!(result_state(&failed(1, Failure::NotFound)), 4);
        assert_eq!(result_state(&failed(1, Failure::Interrupted)), 3);
        let mut r = failed(7, Failure::Busy);
        r.outcome = Outcome::Pose {
            pose: Default::default(),
            score: 0.5,
            accepted: false,
        };
        assert_eq!(result_state(&r), 1);
        let d = to_result_data(&r, &JobMeta::default(), "est");
        assert_eq!(d.job_id.id.as_ref(), "7");
        assert_eq!(d.result_id.id.as_ref(), "7");
        let Some(Variant::String(s)) = d
            .result_content
            .clone()
            .flatten()
            .and_then(|c| c.first().cloned())
        else {
            panic!("content is one string");
        };
        let v: serde_json::Value = serde_json::from_str(s.as_ref()).unwrap();
        assert_eq!(v["status"], "ng");
        assert_eq!(v["seq"], 7);
        // 2023-11-14T22:13:20Z
        assert_eq!(
            utc(1_700_000_000_000).to_rfc3339(),
            "2023-11-14T22:13:20.000Z"
        );
    }

    #[test]
    fn the_content_carries_every_instances_picks() {
        use dcspose_protocol::result::{part_name, Instance};
        let mut r = failed(8, Failure::Busy);
        r.outcome = Outcome::Pose {
            pose: Default::default(),
            score: 0.9,
            accepted: true,
        };
        let picks = [(false, 0.71f32), (true, 0.96), (true, 0.5)];
        for (k, &(pickable, visible)) in picks.iter().enumerate() {
            let inst = Instance {
                part: part_name("bracket").unwrap(),
                score: 0.9 - 0.1 * k as f32,
                visible,
                pickable,
                ..Instance::default()
            };
            r.instances.push(inst).unwrap();
        }
        let d = to_result_data(&r, &JobMeta::default(), "est");
        let Some(Variant::String(s)) = d.result_content.flatten().and_then(|c| c.first().cloned())
        else {
            panic!("content is one string");
        };
        let v: serde_json::Value = serde_json::from_str(s.as_ref()).unwrap();
        let got = v["instances"].as_array().expect("instances in the content");
        assert_eq!(got.len(), picks.len());
        for (k, (i, &(pickable, visible))) in got.iter().zip(&picks).enumerate() {
            assert_eq!(i["pickable"], pickable, "instance {k}");
            let seen = i["visible"].as_f64().expect("visible is a number");
            assert!(
                (seen - f64::from(visible)).abs() < 1e-3,
                "instance {k}: {seen}"
            );
        }
        // The daemon's order: the first pickable is the second instance.
        let first = got.iter().position(|i| i["pickable"] == true);
        assert_eq!(first, Some(1));
    }

    #[test]
    fn the_store_is_bounded_and_matches_jobs() {
        let mut s = Store::new(2);
        let meta = JobMeta {
            meas_id: Some(MeasId {
                id: "m".into(),
                description: None,
            }),
            ..Default::default()
        };
        s.job(5, meta.clone());
        assert_eq!(
            s.result(failed(4, Failure::Busy)),
            Some((JobMeta::default(), false))
        );
        assert_eq!(
            s.result(failed(5, Failure::Busy)),
            Some((meta.clone(), true))
        );
        assert_eq!(
            s.result(failed(5, Failure::Busy)),
            None,
            "a repeat is dropped"
        );
        s.result(failed(6, Failure::Busy));
        assert!(s.get(4).is_none(), "oldest dropped");
        assert_eq!(s.get(5).unwrap().1, meta);
        for j in 0..10 {
            s.job(100 + j, JobMeta::default());
        }
        assert_eq!(s.len(), (2, 2));
    }
}
