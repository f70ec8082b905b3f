//! The gains files' laws, closed where they run: the ensemble's gains file (position law at the
//! position loop's rate, attitude law at the attitude loop's) and each variant's (the law of its
//! role), with the plant's rotor lag, must give a stable discrete closed loop with a margin
//! ([`aerograsp_control::stability`]). The refusal names the gains file, its line and field.

use std::path::Path;

use aerograsp_control::stability::{check_pd_gains, ATTITUDE_AXES, POSITION_AXES};
use aerograsp_hinf::GainsFile;
use nalgebra::Vector3;

use crate::{locate, Ensemble, FieldError, ServiceKind};

/// Which of a gains file's laws a service flies.
fn law_of(service: ServiceKind) -> Option<(&'static str, [&'static str; 3])> {
    match service {
        ServiceKind::PositionCtl => Some(("translation", POSITION_AXES)),
        ServiceKind::AttitudeCtl => Some(("rotation", ATTITUDE_AXES)),
        _ => None,
    }
}

impl Ensemble {
    /// Every gains file against the loops that fly it. `field` is the ensemble file's field
    /// that named the file (`ensemble.gains_file`, `variant[i].gains_file`); `services` the
    /// loops that use it.
    pub(crate) fn check_gains_stability(
        &self,
        field: &str,
        rel: &str,
        path: &Path,
        gains: &GainsFile,
        services: &[ServiceKind],
    ) -> Result<(), FieldError> {
        let lag_s = self.vehicle.motor_time_constant_s;
        for p in self
            .processes
            .iter()
            .filter(|p| services.contains(&p.service))
        {
            let Some((group, axes)) = law_of(p.service) else {
                continue;
            };
            let g = if group == "rotation" {
                &gains.rotation
            } else {
                &gains.translation
            };
            let (k_p, k_d) = (Vector3::from(g.k_p), Vector3::from(g.k_d));
            if let Err(e) = check_pd_gains(&k_p, &k_d, p.timing.rate_hz, lag_s, axes) {
                let line = std::fs::read_to_string(path)
                    .ok()
                    .and_then(|t| locate::line_of_path(&t, &format!("{group}.k_p")))
                    .map(|l| format!(":{l}"))
                    .unwrap_or_default();
                return Err(FieldError::new(
                    field,
                    format!(
                        "{rel}{line}: {group}.k_p/k_d[{}] unstable in {} ({}): {e}",
                        e.index,
                        p.name,
                        p.service.as_str()
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The services a variant of `role` runs as (the process filling the role).
    pub(crate) fn services_of_role(&self, role: &str) -> Vec<ServiceKind> {
        self.role(role)
            .map(|(_, p)| vec![p.service])
            .unwrap_or_default()
    }
}
