//! `summary.md`: the summary as tables.

use std::path::Path;

use super::error::ReportError;
use super::stats::EstimateError;
use super::summary::Summary;

/// Writes `summary.md`: the run and, per estimated joint, vision's error, as a table.
pub fn write_summary_markdown(path: &Path, summary: &Summary) -> Result<(), ReportError> {
    let mut md = format!(
        "# {} on {}\n\n{:.1} sim s in {:.1} wall s, {} camera frame pairs, {} estimated, \
         mean fit residual {:.2} px.\n\n",
        summary.scenario,
        summary.robot,
        summary.sim_s,
        summary.wall_s,
        summary.captured_frames,
        summary.estimated_frames,
        summary.mean_residual_px
    );
    if !summary.joints.is_empty() {
        md.push_str(
            "| joint | mean abs err (rad) | RMS (rad) | max abs (rad) | sign flips | frames | a marker hidden: frames, mean, max (rad) | within 1 / 2 sigma | independent errors: a calibrated sigma's 95 % range, 1 / 2 |\n",
        );
        md.push_str("| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n");
        for (joint, e) in &summary.joints {
            md.push_str(&format!(
                "| {joint} | {:.4} | {:.4} | {:.4} | {} | {} | {}, {:.4}, {:.4} | {:.2} / {:.2} | {} |\n",
                e.mean_abs_err,
                e.rms_err,
                e.max_abs_err,
                e.sign_flips,
                e.frames,
                e.hidden_frames,
                e.hidden_mean_abs_err,
                e.hidden_max_abs_err,
                e.within_1_sigma,
                e.within_2_sigma,
                calibrated_cell(e)
            ));
        }
        md.push('\n');
    }
    if !summary.detections.is_empty() {
        md.push_str("| camera | marker | missed | partial |\n| --- | --- | --- | --- |\n");
        for (camera, markers) in &summary.detections {
            for (marker, d) in markers {
                md.push_str(&format!(
                    "| {camera} | {marker} | {} | {} |\n",
                    d.missed, d.partial
                ));
            }
        }
        md.push('\n');
    }
    if let Some(t) = &summary.tracking {
        md.push_str(&format!(
            "Tracking after {:.0} s ({} frames, {} with the target in reach): RMS {:.4} m over the \
             reachable part (max {:.4} m), RMS {:.4} m over all (max {:.4} m), beyond the closest \
             reach {:.4} m RMS (max {:.4} m, over 0.1 m in {} frames); target located by \
             vision in {} frames, {:.4} m RMS from the truth; jitter while holding {:.2e} rad.\n\n",
            t.settle_s,
            t.frames,
            t.reachable_frames,
            t.rms_reachable_m,
            t.max_reachable_m,
            t.rms_m,
            t.max_m,
            t.excess_rms_m,
            t.excess_max_m,
            t.excess_over_0_1_m_frames,
            t.target_seen_frames,
            t.target_vision_rms_m,
            t.hold_jitter_rad
        ));
        let by: Vec<String> = t
            .target_by_sighting
            .iter()
            .map(|(how, f)| {
                format!(
                    "{how} {} frames, the track {:.4} m RMS off (over {}), located in {} at {:.4} m \
                     RMS, in reach {} (end effector {:.4} m RMS off, the track {:.4} m)",
                    f.frames,
                    f.track_rms_m,
                    f.track_frames,
                    f.located_frames,
                    f.located_rms_m,
                    f.reachable_frames,
                    f.reachable_rms_m,
                    f.reachable_track_rms_m
                )
            })
            .collect();
        if !by.is_empty() {
            md.push_str(&format!(
                "The target by how the cameras saw it (after {:.0} s): {}.\n\n",
                t.settle_s,
                by.join("; ")
            ));
        }
    }
    if let Some(fk) = &summary.fk_check {
        md.push_str(&format!(
            "Forward-kinematics check, {} held poses (frame of joint1, m; each averaged over its \
             settled frames): mean |image - K(q est)| {:.4} m (max {:.4}), mean |image - K(q true)| \
             {:.4} m, mean |K(q est) - K(q true)| {:.4} m.\n\n",
            fk.poses,
            fk.mean_image_vs_fk_m,
            fk.max_image_vs_fk_m,
            fk.mean_image_vs_truth_m,
            fk.mean_fk_vs_truth_m
        ));
        md.push_str("| pose | q true | q est | end effector from images | K(q est) | K(q true) | image vs K(q est) | image vs K(q true) |\n");
        md.push_str("| --- | --- | --- | --- | --- | --- | --- | --- |\n");
        let list = |v: &[f64], digits: usize| {
            v.iter()
                .map(|x| format!("{x:.digits$}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        for r in &fk.rows {
            md.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {:.4} | {:.4} |\n",
                r.pose,
                list(&r.q_true, 3),
                list(&r.q_est, 3),
                list(&r.image, 3),
                list(&r.fk_est, 3),
                list(&r.fk_true, 3),
                r.image_vs_fk(),
                r.image_vs_truth()
            ));
        }
        md.push('\n');
    }
    md.push_str("| joint | physics vs command RMS (rad) | max (rad) | within limits |\n| --- | --- | --- | --- |\n");
    for (joint, t) in &summary.physics_tracking {
        md.push_str(&format!(
            "| {joint} | {:.5} | {:.5} | {} |\n",
            t.rms_err, t.max_abs_err, t.within_limits
        ));
    }
    std::fs::write(path, md).map_err(|source| ReportError::Io {
        file: path.to_path_buf(),
        source,
    })
}

/// The independent errors, a calibrated sigma's ranges on them, and which shares fall outside.
fn calibrated_cell(e: &EstimateError) -> String {
    e.calibrated.as_ref().map_or_else(
        || "-".to_string(),
        |c| c.describe(e.within_1_sigma, e.within_2_sigma),
    )
}
