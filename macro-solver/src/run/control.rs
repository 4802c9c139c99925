//! User commands to a running macro over iceoryx2: `mss swap RUN_DIR --model NAME
//! [--params FILE]` and `mss workers RUN_DIR N` send a [`CommandMsg`] on the
//! request–response service `mss/<session>/command` (the session id and the prefix are in
//! `RUN_DIR/status.json`); the macro takes it at the next step boundary, applies it and
//! answers with a [`CommandReply`] saying what was done or why not.
//!
//! A swap's parameters travel through the run directory: the sender validates them and
//! writes them as JSON to `RUN_DIR/requests/`, the message names the file. Everything in a
//! message is checked by the macro again (session, protocol version, kind, model code,
//! file name, parameters, worker count): a malformed command is refused with a reply and
//! a log line, and the run goes on.

use crate::run::status::Status;
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::request_response::PortFactory;
use micro_pool::ModelParams;
use micro_pool::ipc::{self, Ipc, iox};
use protocol::{
    COMMAND_TEXT_LEN, Channel, CommandKind, CommandMsg, CommandReply, ModelKind, PROTOCOL_VERSION,
    Role, RunId,
};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

pub use crate::coupling::iceoryx::MAX_WORKERS;

/// A command as the run applies it.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Swap to this model (boxed: model parameters are large beside a worker count).
    Swap(Box<ModelParams>),
    /// Resize the pool to this many workers (0: in-process).
    Workers(usize),
}

type Active = ActiveRequest<Ipc, CommandMsg, (), CommandReply, ()>;

/// The macro's end of the command service.
pub struct CommandServer {
    // Port before service before node: fields drop in declaration order.
    server: Server<Ipc, CommandMsg, (), CommandReply, ()>,
    _service: PortFactory<Ipc, CommandMsg, (), CommandReply, ()>,
    _node: Node<Ipc>,
    session: RunId,
}

/// A received command, to be answered.
pub struct Request {
    active: Active,
    /// The message as received.
    pub msg: CommandMsg,
}

impl Request {
    /// Answer it.
    pub fn reply(self, r: CommandReply) {
        // A sender that gave up waiting is not the run's problem.
        let _ = self.active.send_copy(r);
    }
}

fn service_name(session: RunId) -> Result<ServiceName, ipc::IpcError> {
    let s = protocol::service_name(session, Channel::Command);
    ServiceName::new(&s).map_err(iox(format!("service name `{s}`")))
}

impl CommandServer {
    /// Create the command service of `session` under `prefix`.
    pub fn create(session: RunId, prefix: &str) -> Result<Self, ipc::IpcError> {
        iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Error);
        let config = ipc::config(prefix)?;
        let node = ipc::node(&protocol::node_name(session, Role::Macro), &config)?;
        let service = node
            .service_builder(&service_name(session)?)
            .request_response::<CommandMsg, CommandReply>()
            .max_servers(1)
            .max_clients(4)
            .max_nodes(8)
            .max_active_requests_per_client(1)
            .max_response_buffer_size(1)
            .create()
            .map_err(iox("create the command service"))?;
        let server = service
            .server_builder()
            .create()
            .map_err(iox("command server"))?;
        Ok(CommandServer {
            server,
            _service: service,
            _node: node,
            session,
        })
    }

    /// The session id.
    pub fn session(&self) -> RunId {
        self.session
    }

    /// A command, if one came (never blocks).
    pub fn poll(&self) -> Option<Request> {
        match self.server.receive() {
            Ok(Some(active)) => {
                let msg = *active.payload();
                Some(Request { active, msg })
            }
            _ => None,
        }
    }
}

/// Check a received message and turn it into a [`Command`]; the error is the reply text.
/// `melt`: the slip-link melt a bare `rolie-poly` stands in for.
pub fn parse(
    msg: &CommandMsg,
    session: RunId,
    run_dir: &Path,
    melt: Option<&micro_pool::ModelParams>,
) -> Result<Command, String> {
    if msg.run_id != session.0 {
        return Err(format!(
            "command for session {:016x}, this run is session {session}",
            msg.run_id
        ));
    }
    if msg.protocol_version != PROTOCOL_VERSION {
        return Err(format!(
            "command of protocol version {}, this run speaks version {PROTOCOL_VERSION}",
            msg.protocol_version
        ));
    }
    match CommandKind::from_code(msg.kind) {
        Some(CommandKind::Workers) => {
            let n = msg.workers as usize;
            if n > MAX_WORKERS {
                return Err(format!("{n} workers: at most {MAX_WORKERS}"));
            }
            Ok(Command::Workers(n))
        }
        Some(CommandKind::Swap) => {
            let kind = ModelKind::from_code(msg.model)
                .ok_or_else(|| format!("unknown model code {}", msg.model))?;
            if msg.text_len as usize > COMMAND_TEXT_LEN {
                return Err(format!(
                    "text length {} past the {COMMAND_TEXT_LEN}-byte field",
                    msg.text_len
                ));
            }
            let name = msg.text();
            let params = if name.is_empty() {
                crate::config::model_from_table(kind.name(), &toml::Table::new(), melt)?
            } else {
                let file = name
                    .strip_prefix("requests/")
                    .filter(|f| {
                        !f.is_empty()
                            && f.ends_with(".json")
                            && f.chars()
                                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
                            && !f.starts_with('.')
                    })
                    .ok_or_else(|| {
                        format!("parameter file `{name}`: must be requests/<name>.json in the run directory")
                    })?;
                let path = run_dir.join("requests").join(file);
                let text = std::fs::read_to_string(&path)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                let p: ModelParams =
                    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
                p.validate()
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                p
            };
            if params.kind() != kind {
                return Err(format!(
                    "the message names model {kind}, its parameters are for {}",
                    params.kind()
                ));
            }
            Ok(Command::Swap(Box::new(params)))
        }
        None => Err(format!("unknown command kind {}", msg.kind)),
    }
}

/// The sender's end: deliver `msg` (its session filled in from `RUN_DIR/status.json`) to
/// the run in `run_dir` and wait up to `timeout` for the reply.
pub fn send(
    run_dir: &Path,
    mut msg: CommandMsg,
    timeout: Duration,
) -> anyhow::Result<CommandReply> {
    let status = Status::read(run_dir)?;
    if !status.macro_alive() || !matches!(status.state.as_str(), "running" | "recovering") {
        anyhow::bail!(
            "the run in {} is not running ({}; macro pid {}): commands go to a running run; a stopped one continues with `mss resume {} [--workers N]`",
            run_dir.display(),
            status.state,
            status.macro_pid,
            run_dir.display()
        );
    }
    let session: RunId = status
        .session
        .parse()
        .map_err(|e: String| anyhow::anyhow!("{}: {e}", run_dir.display()))?;
    msg.run_id = session.0;
    iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Error);
    let config = ipc::config(&status.prefix)?;
    let node = ipc::node(
        &protocol::node_name(
            session,
            Role::Command {
                pid: std::process::id(),
            },
        ),
        &config,
    )?;
    let service = node
        .service_builder(&service_name(session)?)
        .request_response::<CommandMsg, CommandReply>()
        .open()
        .map_err(|e| {
            anyhow::anyhow!(
                "cannot reach the command service of run {} (session {session}): {e:?}",
                run_dir.display()
            )
        })?;
    let client = service
        .client_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("command client: {e:?}"))?;
    let pending = client
        .send_copy(msg)
        .map_err(|e| anyhow::anyhow!("send the command: {e:?}"))?;
    let start = Instant::now();
    loop {
        if let Some(r) = pending
            .receive()
            .map_err(|e| anyhow::anyhow!("receive the reply: {e:?}"))?
        {
            return Ok(*r.payload());
        }
        if start.elapsed() > timeout {
            anyhow::bail!(
                "no reply from the run in {} within {:.0} s (it takes commands between steps)",
                run_dir.display(),
                timeout.as_secs_f64()
            );
        }
        if !status.macro_alive() {
            anyhow::bail!(
                "the macro of the run in {} (pid {}) ended before it answered",
                run_dir.display(),
                status.macro_pid
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `mss swap`: validate the parameters, write them to `RUN_DIR/requests/`, send.
pub fn swap(
    run_dir: &Path,
    model: &str,
    params_file: Option<&Path>,
    timeout: Duration,
) -> anyhow::Result<CommandReply> {
    let kind = ModelKind::from_name(model).map_err(|e| anyhow::anyhow!(e))?;
    let mut msg = CommandMsg::new(RunId(0), CommandKind::Swap);
    msg.model = kind as u32;
    if params_file.is_none() && kind == ModelKind::RoliePoly {
        // A bare `rolie-poly`: the run picks the fit to its own slip-link melt.
        return send(run_dir, msg, timeout);
    }
    let table: toml::Table = match params_file {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| anyhow::anyhow!("{}: cannot read: {e}", p.display()))?;
            toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
        None => toml::Table::new(),
    };
    let params = crate::config::model_from_table(model, &table, None).map_err(|e| {
        anyhow::anyhow!(
            "{}: {e}",
            params_file.map_or("model parameters".into(), |p| p.display().to_string())
        )
    })?;
    let dir = run_dir.join("requests");
    std::fs::create_dir_all(&dir)
        .map_err(|e| anyhow::anyhow!("{}: cannot create: {e}", dir.display()))?;
    let name = format!(
        "swap-{}-{}.json",
        std::process::id(),
        (crate::run::status::unix_now() * 1e6) as u64
    );
    let path: PathBuf = dir.join(&name);
    std::fs::write(&path, serde_json::to_string_pretty(&params)?)
        .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", path.display()))?;
    msg.text_len = protocol::put_text(&mut msg.text, &format!("requests/{name}"));
    send(run_dir, msg, timeout)
}

/// `mss workers`: ask for `n` workers.
pub fn workers(run_dir: &Path, n: usize, timeout: Duration) -> anyhow::Result<CommandReply> {
    if n > MAX_WORKERS {
        anyhow::bail!("{n} workers: at most {MAX_WORKERS}");
    }
    let mut msg = CommandMsg::new(RunId(0), CommandKind::Workers);
    msg.workers = n as u32;
    send(run_dir, msg, timeout)
}

#[cfg(test)]
mod tests {
    use super::*;
    use micro_pool::models::rolie_poly::slip_link_fit_of;
    use micro_pool::models::slip_link::Preset;

    /// A live swap to `rolie-poly` without parameters (what `mss swap RUN --model
    /// rolie-poly` sends) is resolved by the run against its own melt.
    #[test]
    fn a_bare_live_rolie_poly_swap_takes_the_running_melts_fit() {
        let session = RunId(7);
        let mut msg = CommandMsg::new(session, CommandKind::Swap);
        msg.model = ModelKind::RoliePoly as u32;
        let melt = |preset: &str| -> ModelParams {
            toml::from_str(&format!(
                "name = \"slip-link\"\nz0 = 7.0\nchains = 10\npreset = \"{preset}\""
            ))
            .unwrap()
        };
        let dir = Path::new("/nonexistent");
        for (name, preset) in [("literal", Preset::Literal), ("paper", Preset::Paper)] {
            let m = melt(name);
            match parse(&msg, session, dir, Some(&m)) {
                Ok(Command::Swap(p)) => assert_eq!(*p, slip_link_fit_of(preset), "{name}"),
                other => panic!("{name}: {other:?}"),
            }
        }
        let scaled: ModelParams =
            toml::from_str("name = \"slip-link\"\nz0 = 7.0\nchains = 10\nstress-scale = \"paper\"")
                .unwrap();
        let e = parse(&msg, session, dir, Some(&scaled)).unwrap_err();
        assert!(e.contains("polymer viscosity"), "{e}");
    }
}
