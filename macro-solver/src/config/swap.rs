//! Model swaps: the `[[swap]]` tables of a config, and the parameters of a model named
//! in a swap (scheduled or live).

use micro_pool::ModelParams;
use micro_pool::math::Real;
use serde::{Deserialize, Serialize};

/// One `[[swap]]` table: at time `at` the micro model becomes `model`, whose parameters
/// are the table's other keys (as in `[model]`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub struct SwapConfig {
    /// Time of the swap (τe).
    pub at: Real,
    /// Name of the new model.
    pub model: String,
    /// Its parameters.
    #[serde(flatten)]
    pub params: toml::Table,
}

/// A validated scheduled swap.
#[derive(Debug, Clone, PartialEq)]
pub struct ScheduledSwap {
    /// Time (τe).
    pub at: Real,
    /// The new model.
    pub model: ModelParams,
}

/// The parameters of model `name` from the keys of `table` (as in `[model]`, without
/// `name`). Without keys, `rolie-poly` means the Rolie-Poly fit to the slip-link melt of
/// the run, `melt` (see [`rolie_poly_stand_in`]); other models need their required keys.
pub fn model_from_table(
    name: &str,
    table: &toml::Table,
    melt: Option<&ModelParams>,
) -> Result<ModelParams, String> {
    let kind = micro_pool::ModelKind::from_name(name)?;
    if table.is_empty() && kind == micro_pool::ModelKind::RoliePoly {
        return rolie_poly_stand_in(melt);
    }
    let mut t = table.clone();
    if let Some(n) = t.remove("name")
        && n.as_str() != Some(name)
    {
        return Err(format!("`name` = {n} contradicts the model `{name}`"));
    }
    t.insert("name".into(), toml::Value::String(name.into()));
    let p: ModelParams = toml::Value::Table(t)
        .try_into()
        .map_err(|e: toml::de::Error| e.to_string().trim_end().to_string())?;
    p.validate().map_err(|e| e.to_string())?;
    Ok(p)
}

/// The committed Rolie-Poly fit that stands in for the slip-link melt `melt`
/// (`micro-pool/data/rheo/rp/rp_fit.json` for the literal set, `rp_fit_paper.json` for the
/// paper set); the literal set's without a slip-link melt. Refused where the fit would not
/// be the same melt: another Z0, a-create or end rule, or a flow stress scaled by an η0
/// other than the fit's (`stress-scale = "paper"`, an explicit `eta0`), which would change
/// the flow's polymer viscosity at the swap.
pub fn rolie_poly_stand_in(melt: Option<&ModelParams>) -> Result<ModelParams, String> {
    let Some(ModelParams::SlipLink(p)) = melt else {
        return Ok(micro_pool::models::rolie_poly::slip_link_fit());
    };
    let give = "give the Rolie-Poly parameters (beta, modes) instead";
    if !p.default_fit_applies() {
        return Err(format!(
            "a bare `rolie-poly` is the committed fit to the slip-link melt z0 = 7, a-create = 4/3, \
             cr-defect-to-ends = false; this run's melt is z0 = {}, a-create = {}, \
             cr-defect-to-ends = {}: {give}",
            p.z0, p.a_create, p.cr_defect_to_ends
        ));
    }
    let fit = micro_pool::models::rolie_poly::slip_link_fit_of(p.preset);
    let (melt_eta0, fit_eta0) = (p.eta0(), fit.eta0());
    // Also refused where the melt's η0 is unknown (NaN).
    let same_scale = (melt_eta0 - fit_eta0).abs() <= 0.01 * fit_eta0;
    if !same_scale {
        return Err(format!(
            "a bare `rolie-poly` is the committed fit to the `{}` melt, whose stress the flow \
             would take at the fit's η0 = {fit_eta0:.1}; this run scales the melt's stress by \
             η0 = {melt_eta0:.1} (stress-scale = \"{}\"{}), so the swap would change the \
             flow's polymer viscosity: {give}",
            p.preset.name(),
            p.stress_scale.name(),
            if p.eta0.is_some() { ", eta0 given" } else { "" }
        ));
    }
    Ok(fit)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use micro_pool::models::rolie_poly::slip_link_fit_of;
    use micro_pool::models::slip_link::Preset;

    fn scene(model: &str) -> String {
        format!(
            "version = 1\nname = \"t\"\n[geometry]\nkind = \"channel\"\nlength = 10.0\nwidth = 20.0\n\
             [physics]\nc1 = 0.01\nc2 = 0.123\nc3 = 25.0\nforce = [0.02, 0.0]\n\
             [time]\nend = 1.0\noutput-interval = 0.5\n[model]\n{model}\n\
             [[swap]]\nat = 0.5\nmodel = \"rolie-poly\"\n"
        )
    }

    /// A bare scheduled `rolie-poly` is the fit to the run's own parameter set: η0 260.6
    /// for the literal set, 510.1 for the paper set (half of it would halve the flow's
    /// polymer viscosity at the swap).
    #[test]
    fn a_bare_rolie_poly_swap_is_the_fit_to_the_runs_melt() {
        for (preset, key) in [
            (Preset::Literal, ""),
            (Preset::Paper, "preset = \"paper\"\n"),
        ] {
            let text = scene(&format!(
                "name = \"slip-link\"\nz0 = 7.0\nchains = 10\n{key}"
            ));
            let cfg = Config::from_str(&text, "t.toml").unwrap();
            assert_eq!(cfg.swaps[0].model, slip_link_fit_of(preset), "{preset:?}");
        }
        let fits = [Preset::Literal, Preset::Paper].map(|p| slip_link_fit_of(p).eta0());
        assert!((fits[1] / fits[0] - 1.96).abs() < 0.01, "{fits:?}");
        // Without a slip-link melt in the run: the literal set's fit.
        let cfg = Config::from_str(&scene("name = \"oldroyd-b\"\nlambda = 1.0"), "t.toml").unwrap();
        assert_eq!(cfg.swaps[0].model, slip_link_fit_of(Preset::Literal));
    }

    /// The fit stands in only where the flow would take the melt's stress at the same η0.
    #[test]
    fn a_bare_rolie_poly_swap_refuses_another_stress_scale_or_melt() {
        let slip = "name = \"slip-link\"\nz0 = 7.0\nchains = 10\n";
        for (extra, want) in [
            (
                "stress-scale = \"paper\"",
                "η0 = 154.7 (stress-scale = \"paper\")",
            ),
            (
                "eta0 = 100.0",
                "η0 = 100.0 (stress-scale = \"measured\", eta0 given)",
            ),
            ("z0 = 10.0", "this run's melt is z0 = 10"),
        ] {
            let model = if extra.starts_with("z0") {
                format!(
                    "name = \"slip-link\"\nchains = 10\n{extra}\nequilibration = {{ time = 10.0 }}\neta0 = 500.0\nsigma-eq = 2.9"
                )
            } else {
                format!("{slip}{extra}")
            };
            let e = Config::from_str(&scene(&model), "t.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains("swap[0]") && e.contains(want), "{extra}: {e}");
        }
        // Given parameters are taken as they are.
        let m = model_from_table(
            "rolie-poly",
            &toml::from_str("beta = 0.3\nmodes = [{ g = 1.0, tau-d = 4.0, tau-r = 1.0 }]").unwrap(),
            None,
        )
        .unwrap();
        assert_eq!(m.kind(), micro_pool::ModelKind::RoliePoly);
    }
}
