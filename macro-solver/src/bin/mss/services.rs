//! `mss services RUN_DIR`: the iceoryx2 nodes and services of a run (the iceoryx2 CLI
//! is not needed; this reads the same node and service lists through the API).

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use micro_pool::ipc::{self, Ipc};
use protocol::{RunInfo, run_of_name};
use std::fmt::Write;
use std::path::Path;

/// A report of the run's nodes (with state and process) and services (with pattern and
/// the number of nodes attached), one per line.
pub fn report(run_dir: &Path) -> anyhow::Result<String> {
    // iceoryx2 warns that it found no config file; the run's config is built in code.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let info = RunInfo::read(run_dir)?;
    let config = ipc::config(&info.prefix)?;
    let run = info.run_id;
    let mut out = String::new();
    writeln!(
        out,
        "run {run} (prefix {}, protocol {}, {} particles, {} workers, macro pid {})",
        info.prefix, info.protocol_version, info.particles, info.workers, info.macro_pid
    )?;
    writeln!(out, "nodes:")?;
    let mut nodes = Vec::new();
    Node::<Ipc>::list(&config, |state| {
        let (label, details) = match &state {
            NodeState::Alive(v) => ("alive", v.details().clone()),
            NodeState::Dead(v) => ("dead", v.details().clone()),
            NodeState::Inaccessible(_) => ("inaccessible", None),
            NodeState::Undefined(_) => ("undefined", None),
        };
        if let Some(d) = details {
            let name = d.name().as_str().to_string();
            if run_of_name(&name) == Some(run) {
                nodes.push(format!(
                    "  {label:<6} pid {:<8} {name}",
                    d.process_id().value()
                ));
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("cannot list iceoryx2 nodes: {e:?}"))?;
    nodes.sort();
    if nodes.is_empty() {
        writeln!(out, "  (none: the run is not running)")?;
    }
    for n in nodes {
        writeln!(out, "{n}")?;
    }
    writeln!(out, "services:")?;
    let mut services = Vec::new();
    Ipc::list(&config, |s| {
        let name = s.static_details.name().as_str().to_string();
        if run_of_name(&name) == Some(run) {
            use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as P;
            let pattern = match s.static_details.messaging_pattern() {
                P::PublishSubscribe(_) => "publish-subscribe",
                P::Event(_) => "event",
                _ => "other",
            };
            let attached = s.dynamic_details.as_ref().map_or(0, |d| d.nodes.len());
            services.push(format!(
                "  {pattern:<17} {name}  ({attached} nodes attached)"
            ));
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("cannot list iceoryx2 services: {e:?}"))?;
    services.sort();
    if services.is_empty() {
        writeln!(out, "  (none)")?;
    }
    for s in services {
        writeln!(out, "{s}")?;
    }
    Ok(out)
}
