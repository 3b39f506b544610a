//! `motionctl figures`: regenerates the paper's Figures 1, 2, 3 and 8 from
//! the library, as SVG files.

use std::f64::consts::TAU;
use std::path::Path;

use anyhow::Result;
use motion_policy::{
    Demonstration, FitOptions, Freeze, Frequency, KernelBank, Modulation, OscillatorParams,
    OscillatorState, Pattern, Policy, PolicyConfig, TempoMode, fit, rollout,
};

use crate::offline::write_new;
use crate::plot::{Panel, Series, Span, render};

fn fig2_target(t: f64) -> f64 {
    (TAU * t).sin() + (3.0 * TAU * t).cos()
}

/// The Fig 2 pattern: `sin(2πt) + cos(6πt)`, k = 2π, E0 = 0.5, y_m = −1, dt = 1 ms.
fn fig2_pattern() -> Result<Pattern> {
    let times: Vec<f64> = (0..=10_000).map(|i| i as f64 * 1e-3).collect();
    let rows = times.iter().map(|&t| vec![fig2_target(t)]).collect();
    let demo = Demonstration::new(vec!["y".into()], times, rows)?;
    let opts = FitOptions {
        frequency_hz: Some(1.0),
        midpoint: Some(vec![-1.0]),
        ..FitOptions::default()
    };
    Ok(fit(&demo, &opts)?.pattern)
}

pub(crate) fn cmd_figures(out: &Path) -> Result<()> {
    std::fs::create_dir_all(out)?;
    let pattern = fig2_pattern()?;
    write_new(&out.join("fig1_limit_cycle.svg"), &fig1())?;
    write_new(&out.join("fig2_time_evolution.svg"), &fig2(&pattern)?)?;
    write_new(&out.join("fig3_perturbation.svg"), &fig3(&pattern)?)?;
    write_new(&out.join("fig8_modulation.svg"), &fig8(&pattern)?)?;
    out!("figures written to {}", out.display());
    Ok(())
}

fn fig1() -> String {
    let p = OscillatorParams {
        e0: 0.5,
        k: TAU,
        mu: 10.0,
        slowdown: 1.0,
        scale_z: false,
    };
    let mut panel = Panel::new("phase plane (u, z), μ = 10, k = 2π, E0 = 0.5", "u", "z");
    panel.equal_aspect = false;
    let cycle: Vec<OscillatorState> = (0..=400)
        .map(|i| OscillatorState::on_limit_cycle(TAU * i as f64 / 400.0, 0.5, TAU))
        .collect();
    panel.series.push(
        Series::new(
            "limit cycle",
            cycle.iter().map(|s| s.u).collect(),
            cycle.iter().map(|s| s.z).collect(),
        )
        .color("#000"),
    );
    let starts = [
        (0.3, 1.8),
        (-0.3, -1.8),
        (0.01, 0.0),
        (0.0, -0.1),
        (0.25, -0.5),
        (-0.05, 1.5),
    ];
    for (k, &(u, z)) in starts.iter().enumerate() {
        let mut s = OscillatorState { u, z };
        let (mut us, mut zs) = (vec![u], vec![z]);
        for _ in 0..1500 {
            s = p.rk4(s, 1e-3);
            us.push(s.u);
            zs.push(s.z);
        }
        let label = if k == 0 {
            "from other initial states"
        } else {
            ""
        };
        panel
            .series
            .push(Series::new(label, us, zs).dashed().color("#1f77b4"));
    }
    render(
        "Fig 1: the canonical oscillator's stable limit cycle",
        &[panel],
        1,
    )
}

fn fig2(pattern: &Pattern) -> Result<String> {
    let mut p = Policy::new(pattern, &PolicyConfig::default())?;
    let r = rollout(&mut p, 2.0, None, &[])?;
    let t = r.t.clone();
    let demo: Vec<f64> = t.iter().map(|&t| fig2_target(t)).collect();
    let y = Panel::new("y", "t [s]", "y")
        .with(Series::new("y_demo", t.clone(), demo).color("#444"))
        .with(
            Series::new("y (learned)", t.clone(), r.dof(0))
                .color("#d62728")
                .dashed(),
        );
    let ydot = Panel::new("ẏ", "t [s]", "ẏ [1/s]").with(Series::new("", t.clone(), r.ydot.clone()));
    // Kernel activations along the rollout.
    let bank: &KernelBank = &pattern.kernels;
    let mut kernels = Panel::new("Ψ_i (normalised)", "t [s]", "Ψ_i / ΣΨ");
    let mut psi = vec![0.0; bank.len()];
    let mut active = vec![0; bank.len()];
    let mut rows: Vec<Vec<f64>> = vec![Vec::with_capacity(t.len()); bank.len()];
    for &theta in &r.phase {
        bank.normalized(
            motion_policy::kernel_phase_from_cycle_phase(theta),
            &mut psi,
            &mut active,
        );
        for (row, v) in rows.iter_mut().zip(&psi) {
            row.push(*v);
        }
    }
    for row in rows {
        kernels
            .series
            .push(Series::new("", t.clone(), row).color("#2ca02c"));
    }
    let phase = Panel::new("cycle phase θ", "t [s]", "θ [rad]").with(Series::new(
        "",
        t.clone(),
        r.phase.clone(),
    ));
    // u and z from the oscillator on its limit cycle.
    let osc: Vec<OscillatorState> = r
        .phase
        .iter()
        .map(|&th| OscillatorState::on_limit_cycle(th, pattern.e0, pattern.k0()))
        .collect();
    let uz = Panel::new("oscillator", "t [s]", "u, z")
        .with(Series::new(
            "z",
            t.clone(),
            osc.iter().map(|s| s.z).collect(),
        ))
        .with(Series::new(
            "u",
            t.clone(),
            osc.iter().map(|s| s.u).collect(),
        ));
    let energy = Panel::new("energy E", "t [s]", "E").with(Series::new("", t, r.energy.clone()));
    Ok(render(
        "Fig 2: time evolution, y_demo = sin(2πt) + cos(6πt), N = 25, μ = 20, β = 3, k = 2π, E0 = 0.5, y_m = −1",
        &[y, ydot, kernels, phase, uz, energy],
        2,
    ))
}

fn fig3(pattern: &Pattern) -> Result<String> {
    let config = PolicyConfig {
        alpha_u: 200.0,
        alpha_y: 50.0,
        ..PolicyConfig::default()
    };
    let freeze = Freeze {
        start: 1.5,
        end: 3.0,
    };
    let mut a = Policy::new(pattern, &config)?;
    let pert = rollout(&mut a, 6.0, Some(freeze), &[])?;
    let mut b = Policy::new(pattern, &config)?;
    let free = rollout(&mut b, 6.0, None, &[])?;
    let t = pert.t.clone();
    let measured: Vec<f64> = (0..pert.len())
        .map(|i| pert.sample(i).measured.map_or(f64::NAN, |m| m[0]))
        .collect();
    let mut y = Panel::new("y and the blocked ỹ", "t [s]", "y")
        .with(
            Series::new("unperturbed", t.clone(), free.dof(0))
                .color("#999")
                .dashed(),
        )
        .with(Series::new("perturbed y", t.clone(), pert.dof(0)).color("#d62728"))
        .with(Series::new("ỹ (frozen)", t.clone(), measured).color("#000"));
    y.spans.push(Span::new(1.5, 3.0));
    let mut ph = Panel::new("cycle phase θ", "t [s]", "θ [rad]")
        .with(
            Series::new("unperturbed", t.clone(), free.phase.clone())
                .color("#999")
                .dashed(),
        )
        .with(Series::new("perturbed", t.clone(), pert.phase.clone()).color("#d62728"));
    ph.spans.push(Span::new(1.5, 3.0));
    let mut e = Panel::new("energy E", "t [s]", "E")
        .with(Series::new("perturbed", t.clone(), pert.energy.clone()).color("#d62728"));
    e.spans.push(Span::new(1.5, 3.0));
    let mut ydot = Panel::new("ẏ", "t [s]", "ẏ [1/s]")
        .with(
            Series::new("unperturbed", t.clone(), free.ydot.clone())
                .color("#999")
                .dashed(),
        )
        .with(Series::new("perturbed", t, pert.ydot.clone()).color("#d62728"));
    ydot.spans.push(Span::new(1.5, 3.0));
    Ok(render(
        "Fig 3: actual position frozen 1.5–3.0 s, α_u = 200, α_y = 50 (time-scaling coupling)",
        &[y, ph, ydot, e],
        2,
    ))
}

fn fig8(pattern: &Pattern) -> Result<String> {
    let back = Modulation {
        amplitude_scale: Some(1.0),
        frequency: Some(Frequency::Scale(1.0)),
        midpoint_offset: Some(vec![0.0]),
        ramp: 0.2,
        ..Modulation::default()
    };
    let run = |m: Option<Modulation>, tempo: TempoMode| -> Result<(Vec<f64>, Vec<f64>)> {
        let config = PolicyConfig {
            tempo,
            ..PolicyConfig::default()
        };
        let mut p = Policy::new(pattern, &config)?;
        let schedule = match m {
            Some(m) => vec![(3.0, m), (7.0, back.clone())],
            None => vec![],
        };
        let r = rollout(&mut p, 10.0, None, &schedule)?;
        Ok((r.t.clone(), r.dof(0)))
    };
    let panel = |title: &str, m: Option<Modulation>, tempo: TempoMode| -> Result<Panel> {
        let (t, y) = run(m, tempo)?;
        let mut p = Panel::new(title, "t [s]", "y").with(Series::new("", t, y).color("#d62728"));
        p.spans.push(Span::new(3.0, 7.0));
        Ok(p)
    };
    let ramp = 0.2;
    let panels = vec![
        panel("A: learned pattern", None, TempoMode::ShapePreserving)?,
        panel(
            "B: amplitude, E0 × 4",
            Some(Modulation {
                amplitude_scale: Some(2.0),
                ramp,
                ..Modulation::default()
            }),
            TempoMode::ShapePreserving,
        )?,
        panel(
            "C: k × 2, E0 × 4 (paper's tempo)",
            Some(Modulation {
                amplitude_scale: Some(2.0),
                frequency: Some(Frequency::Scale(2.0)),
                ramp,
                ..Modulation::default()
            }),
            TempoMode::Paper,
        )?,
        panel(
            "C': k × 2 (shape-preserving tempo, default)",
            Some(Modulation {
                frequency: Some(Frequency::Scale(2.0)),
                ramp,
                ..Modulation::default()
            }),
            TempoMode::ShapePreserving,
        )?,
        panel(
            "D: midpoint y_m + 1",
            Some(Modulation {
                midpoint_offset: Some(vec![1.0]),
                ramp,
                ..Modulation::default()
            }),
            TempoMode::ShapePreserving,
        )?,
    ];
    Ok(render(
        "Fig 8: online modulation between 3 and 7 s (ramp 0.2 s)",
        &panels,
        2,
    ))
}
