//! Automatic extraction of the base frequency (the paper's future work).
//!
//! (Why this file is long: it is one algorithm — pool the DOFs, choose the
//! period, classify every DOF, refine, list the alternatives — whose steps
//! share private working types; the parts that stand alone live in
//! `nsdf.rs`, `signal.rs`, `harmonic.rs`, `spectrum.rs` and `report.rs`.)
//!
//! Real recordings are not clean sines: accelerometers see both steps of a
//! stride alike (the strongest line is twice the stride frequency), cycles
//! vary, so that a period of several cycles can fit a little better than
//! one, some DOFs are mostly drift (the forward position of a foot over a
//! walk) or noise, and the tempo changes through a turn. The estimate is
//! built to give the period a user means — the stride — on such data and
//! to say how sure it is and what else it considered.
//!
//! 1. **Conditioning.** Each DOF is block-averaged to at most 65 536
//!    samples, its least-squares line removed and scaled to unit variance;
//!    constant DOFs are set aside. `from` restricts the estimate to named
//!    DOFs (the others are still scored, for the report).
//! 2. **Each DOF's own estimate.** The normalised square difference
//!    function `r(τ)` (see [`nsdf`](self::nsdf): 1 where the DOF repeats
//!    after a lag τ, −1 where it is inverted) over all lags by FFT; its key
//!    maxima (one per positive lobe) are the DOF's candidate periods, and
//!    the period rule below picks the DOF's own period and score.
//! 3. **Joint answer.** DOFs whose own score is at least [`MIN_SCORE`] are
//!    pooled, weighted by that score (noise-only DOFs carry nothing);
//!    when some DOF repeats at least three times in the record, DOFs whose
//!    own period is longer than half the record are left out (drift). The
//!    pooled `R(τ)`'s key maxima are the joint candidates; the period rule
//!    picks one. No key maximum (noise, a record too short): the summed
//!    spectrum's fundamental, as in the first version.
//! 4. **DOF roles.** Every DOF is then scored at the joint period. A DOF of
//!    which more than half the variance is slower than the period (removing
//!    a moving average over exactly one period — which passes every
//!    harmonic unchanged — takes it away) is a *trend*: it is used
//!    detrended when what is left repeats (score ≥ [`MIN_SCORE`]), excluded
//!    otherwise. Other DOFs below [`MIN_SCORE`] are excluded as noise only
//!    (no lag repeats them) or as not following the joint period (their
//!    own rhythm differs). The pool is rebuilt from the used DOFs and the
//!    period chosen again (at most twice).
//! 5. **Refinement.** Cycle-to-cycle: the pooled maxima near 1, 2, … K ≤ 8
//!    periods (while they stay above half the first one's height), fitted
//!    by a line through the origin (precision grows with K). Phase-coherent:
//!    the least-squares harmonic model (a line plus up to 6 harmonics of
//!    `f` for every used DOF) around that value, exact for noiseless data
//!    even over 1.5 periods. The coherent value is kept when the two agree
//!    within [`COHERENCE_CYCLES`] cycles over the record; otherwise the
//!    record's tempo changes (a turn, a pause, a speed-up) and a single
//!    phase over the whole record is a compromise, so the cycle-to-cycle
//!    value is reported (on a 39-s foot-IMU walk with a turn: 0.921 Hz
//!    against 0.9136 Hz coherent).
//!
//! **The period rule** (shortest period that explains the data as well as
//! its multiples). Among the candidates take the best one — the lowest
//! upper bound on its dissimilarity `1 − r`, the bound being wider where
//! fewer cycles overlap (`(1 − r)(1 + √(τ/(n − τ)))`, so that a long lag
//! compared over a sliver of the record does not win by chance); its
//! dissimilarity `1 − r` measures how much repeats differ (noise plus
//! cycle-to-cycle variability). A shorter candidate (a key maximum at a
//! shorter lag, with `r ≥` [`MIN_SCORE`]) replaces it when its
//! dissimilarity is at most `RATIO` times the lowest one at its own
//! multiples (2…8 of its periods, measured near each; the best candidate
//! counts when it is one of them) plus `EPS` ([`PERIOD_RATIO`],
//! [`PERIOD_SLACK`]), and no pooled DOF is inverted at it (`r ≤ −`
//! [`MIN_SCORE`]: that DOF does not repeat after that lag, it changes
//! sign); the shortest such candidate wins. Comparing with its own
//! multiples rather than with the best lag keeps a long lag that happens
//! to align two clean halves of a record (a walk, a stop, the same walk)
//! from overruling the stride. So a period of
//! three strides that fits a little better than one (stride-to-stride
//! variability) yields the stride, while the step of a walk (half a
//! stride) is rejected when the two steps differ by more than that: the
//! mediolateral sway, a yaw rate or one leg's joint angles invert or change
//! from one step to the next, so they do not repeat at the step lag, and
//! in the step-alike DOFs the odd harmonics of the stride (the part in
//! which the two steps differ) hold more than a quarter of the
//! cycle-to-cycle variability (`1 − r` at half a period is twice the
//! odd-harmonic share of the variance). Limits: a DOF set that sees both
//! steps identically (only a vertical trunk accelerometer of a very
//! symmetric walker) gives the step frequency; and a pattern that truly
//! repeats only every few cycles, stronger than a quarter of the
//! variability, gives that longer period (the single cycle is then listed
//! among the alternatives). [`FitOptions::frequency_from`] chooses the DOFs
//! when this is not what is wanted.
//!
//! [`FitOptions::frequency_from`]: crate::FitOptions::frequency_from

mod harmonic;
mod nsdf;
mod report;
mod signal;
mod spectrum;

use crate::demo::Preprocessed;
use crate::error::{PolicyError, Result};

use self::harmonic::HarmonicModel;
use self::nsdf::{Lags, Periodicity, Pool, key_maxima, lags_of};
use self::signal::{decimate, normalise, remove_moving_average};
use self::spectrum::spectral_fundamental;

pub use report::{
    CandidateKind, DofPeriodicity, DofRole, Exclusion, FrequencyCandidate, FrequencyEstimate,
    FrequencyReport, Refinement,
};

/// Samples kept per DOF (block averaging above).
const MAX_SAMPLES: usize = 65_536;
/// Samples used by the least-squares refinement (after block averaging).
const REFINE_SAMPLES: usize = 2048;
/// Harmonics in the refinement model.
const MAX_HARMONICS: usize = 6;
/// Periodicity score (`r` at one period, in [−1, 1]) below which a DOF
/// carries no evidence of the rhythm: 0.3 is a cycle whose repeat differs
/// from it by more than a third of its energy.
pub const MIN_SCORE: f64 = 0.3;
/// Fraction of a DOF's variance slower than one period above which the
/// DOF is a trend (detrended before use, or excluded).
pub const MAX_DRIFT: f64 = 0.5;
/// Period rule: a period `1/k` of the best one replaces it when its
/// dissimilarity is at most this many times the best one's (plus
/// [`PERIOD_SLACK`]). 1.5: the part that repeats only every `k` cycles must
/// hold more than a quarter of the cycle-to-cycle variability to count.
pub const PERIOD_RATIO: f64 = 1.5;
/// Absolute slack of the period rule (dissimilarity, i.e. `1 − r`): on
/// clean data a harmonic holding less than 1 % of the variance at the odd
/// positions does not make the period twice as long.
pub const PERIOD_SLACK: f64 = 0.02;
/// Largest phase disagreement, in cycles over the record, between the
/// phase-coherent and the cycle-to-cycle estimates for the coherent one to
/// be kept.
pub const COHERENCE_CYCLES: f64 = 0.05;
/// Most multiples of a candidate period the period rule compares it with.
const MAX_MULTIPLE: usize = 8;
/// Relative tolerance for a candidate to sit at `1/k` of another.
const RATIO_TOLERANCE: f64 = 0.03;
/// Relative half-width of the search window around a lag (tempo drift).
const LAG_WINDOW: f64 = 0.03;
/// Longest list of alternatives in the report.
const MAX_ALTERNATIVES: usize = 5;

/// Estimates the common base frequency of all DOFs of `demo` (the short
/// form of [`analyze_frequency`] with every DOF).
pub fn estimate_frequency(demo: &Preprocessed) -> Result<FrequencyEstimate> {
    analyze_frequency(demo, None).map(|r| r.estimate())
}

/// Checks that every name in `from` is a DOF of `dof_names` and that the
/// list is not empty: the validation of `frequency_from`.
pub fn check_frequency_from(dof_names: &[String], from: &[String]) -> Result<()> {
    select(dof_names, Some(from)).map(|_| ())
}

/// Analyses the base frequency of `demo` (see the module documentation).
///
/// `from` names the DOFs the estimate uses (`None`: all); every DOF is
/// still scored at the joint period for the report. Errors:
/// [`PolicyError::Aperiodic`] when `from` is empty or names a DOF that the
/// demonstration does not have (the message names it), when every used DOF
/// is constant, or when nothing repeats and the spectrum is flat;
/// [`PolicyError::TooShort`] when the record holds less than one period.
pub fn analyze_frequency(demo: &Preprocessed, from: Option<&[String]>) -> Result<FrequencyReport> {
    let names = &demo.dof_names;
    let selected = select(names, from)?;
    if demo.len() < 4 || demo.positions.len() != names.len() {
        return Err(PolicyError::TooShort {
            reason: format!("{} samples; at least 4 are needed", demo.len()),
        });
    }
    let factor = demo.len().div_ceil(MAX_SAMPLES).max(1);
    let dt = demo.dt * factor as f64;
    let signals: Vec<Option<Vec<f64>>> = demo
        .positions
        .iter()
        .map(|c| normalise(&decimate(c, factor)))
        .collect();
    if !signals
        .iter()
        .zip(&selected)
        .any(|(s, &u)| u && s.is_some())
    {
        return Err(PolicyError::Aperiodic {
            reason: format!(
                "no periodic component found: every DOF{} is constant or a straight line once its linear trend is removed (a demonstration must contain at least one period of the movement)",
                if from.is_some() {
                    " in frequency_from"
                } else {
                    ""
                }
            ),
        });
    }
    let n = signals.iter().flatten().map(Vec::len).next().unwrap_or(0);
    let present: Vec<usize> = (0..names.len()).filter(|&i| signals[i].is_some()).collect();
    let refs: Vec<&[f64]> = present
        .iter()
        .filter_map(|&i| signals[i].as_deref())
        .collect();
    let mut lags: Vec<Option<Lags>> = (0..names.len()).map(|_| None).collect();
    for (&i, l) in present.iter().zip(lags_of(&refs)) {
        lags[i] = Some(l);
    }
    let ctx = Context {
        n,
        dt,
        max_lag: n.saturating_sub((n / 12).max(4)),
    };
    let own: Vec<Option<Choice>> = lags
        .iter()
        .map(|l| {
            l.as_ref()
                .and_then(|l| choose(&curve_of(l), ctx.max_lag, |_| false))
        })
        .collect();

    // First pass: the DOFs that repeat on their own, without the slow ones
    // when some DOF repeats three times or more in the record.
    let rhythmic: Vec<usize> = present
        .iter()
        .copied()
        .filter(|&i| selected[i] && own[i].as_ref().is_some_and(|c| c.r >= MIN_SCORE))
        .collect();
    let has_fast = rhythmic
        .iter()
        .any(|&i| own[i].as_ref().is_some_and(|c| c.lag <= n as f64 / 3.0));
    let fallback: Vec<Member> = present
        .iter()
        .copied()
        .filter(|&i| selected[i])
        .map(|dof| Member {
            dof,
            weight: 1.0,
            detrended: false,
        })
        .collect();
    let mut members: Vec<Member> = rhythmic
        .iter()
        .filter_map(|&dof| {
            let c = own[dof].as_ref()?;
            (!has_fast || c.lag <= n as f64 / 2.0).then_some(Member {
                dof,
                weight: c.r,
                detrended: false,
            })
        })
        .collect();
    let mut detrended: Vec<Option<Detrended>> = (0..names.len()).map(|_| None).collect();
    if members.is_empty() {
        // Nothing repeats as recorded: perhaps drift hides the rhythm.
        // Remove a moving average over an eighth of the record (rhythms of
        // eight or more cycles pass) and look again; the DOFs' roles are
        // decided afterwards at the joint period.
        for &i in &present {
            let Some(x) = signals[i].as_ref().filter(|_| selected[i]) else {
                continue;
            };
            let Some((y, _)) = remove_moving_average(x, n as f64 / 8.0) else {
                continue;
            };
            let Some(yl) = lags_of(&[&y]).pop() else {
                continue;
            };
            if let Some(c) = choose(&curve_of(&yl), ctx.max_lag, |_| false)
                .filter(|c| c.r >= MIN_SCORE && c.lag <= n as f64 / 4.0)
            {
                members.push(Member {
                    dof: i,
                    weight: c.r,
                    detrended: true,
                });
                detrended[i] = Some(Detrended {
                    signal: y,
                    lags: yl,
                });
            }
        }
    }
    if members.is_empty() {
        members = fallback.clone();
    }

    let mut decision = decide(&members, &lags, &signals, &detrended, ctx)?;
    let mut roles = Vec::new();
    for _round in 0..3 {
        let next_members;
        (roles, next_members) = classify(
            decision.lag,
            names,
            &selected,
            &signals,
            &lags,
            &own,
            &mut detrended,
            ctx,
        );
        let next_members = if next_members.is_empty() {
            fallback.clone()
        } else {
            next_members
        };
        if next_members == members {
            break;
        }
        members = next_members;
        let next = decide(&members, &lags, &signals, &detrended, ctx)?;
        let moved = (next.lag / decision.lag - 1.0).abs() > RATIO_TOLERANCE;
        decision = next;
        if !moved {
            break;
        }
    }
    if members == fallback && roles.iter().all(|r| r.role == DofRole::Excluded) {
        for (i, d) in roles.iter_mut().enumerate() {
            if selected[i] && signals[i].is_some() {
                d.role = DofRole::Used;
                d.exclusion = None;
                d.reason = format!(
                    "no DOF repeats clearly, so all are used (score {:.2} at the joint period)",
                    d.score
                );
            }
        }
    }

    let pooled = pool(&members, &lags, &detrended);
    let used = member_signals(&members, &signals, &detrended);
    let refined = refine(&decision, &pooled, &used, ctx);
    let lag = 1.0 / (refined.hz * dt);
    let periodicity = pooled
        .best_near(lag, (LAG_WINDOW * lag).max(1.0))
        .map_or(0.0, |(_, r)| r)
        .clamp(0.0, 1.0);
    let (mut agree, mut weight) = (0.0, 0.0);
    for m in &members {
        weight += m.weight;
        // A DOF whose own period is the joint one, or a fraction of it (it
        // sees both steps of a stride alike), supports the joint period.
        if own[m.dof]
            .as_ref()
            .is_some_and(|c| c.lag <= lag * (1.0 + RATIO_TOLERANCE) && related(c.lag, lag))
        {
            agree += m.weight;
        }
    }
    let agreement = if weight > 0.0 { agree / weight } else { 0.0 };
    let alternatives = alternatives(&Evidence {
        decision: &decision,
        pooled: &pooled,
        lag,
        periodicity,
        members: &members,
        lags: &lags,
        own: &own,
        names,
        ctx,
    });
    Ok(FrequencyReport {
        hz: refined.hz,
        confidence: (periodicity * agreement).clamp(0.0, 1.0),
        periodicity,
        periods: demo.duration() * refined.hz,
        refinement: refined.method,
        coherent_hz: refined.coherent,
        cycle_hz: refined.cycle,
        dofs: roles,
        alternatives,
    })
}

/// Sizes shared by the steps.
#[derive(Debug, Clone, Copy)]
struct Context {
    /// Samples per DOF (after block averaging).
    n: usize,
    /// Sample step, seconds.
    dt: f64,
    /// Longest lag considered as a period, samples (1/12 of the record
    /// left to overlap).
    max_lag: usize,
}

impl Context {
    fn duration(&self) -> f64 {
        self.n as f64 * self.dt
    }
}

/// A DOF in the pool.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Member {
    dof: usize,
    weight: f64,
    /// Whether its detrended version is used.
    detrended: bool,
}

/// A drift-dominated DOF after removing a one-period moving average.
struct Detrended {
    signal: Vec<f64>,
    lags: Lags,
}

fn pool<'a>(
    members: &[Member],
    lags: &'a [Option<Lags>],
    det: &'a [Option<Detrended>],
) -> Pool<'a> {
    Pool::new(
        members
            .iter()
            .filter_map(|m| {
                let l = if m.detrended {
                    det[m.dof].as_ref().map(|d| &d.lags)
                } else {
                    lags[m.dof].as_ref()
                };
                l.map(|l| (l, m.weight))
            })
            .collect(),
    )
}

fn member_signals<'a>(
    members: &[Member],
    signals: &'a [Option<Vec<f64>>],
    det: &'a [Option<Detrended>],
) -> Vec<&'a [f64]> {
    members
        .iter()
        .filter_map(|m| {
            if m.detrended {
                det[m.dof].as_ref().map(|d| d.signal.as_slice())
            } else {
                signals[m.dof].as_deref()
            }
        })
        .collect()
}

fn curve_of(l: &Lags) -> Vec<f64> {
    (0..l.len()).map(|t| l.at(t)).collect()
}

/// The period rule's outcome on one periodicity curve.
#[derive(Debug, Clone)]
struct Choice {
    /// Chosen period, samples.
    lag: f64,
    /// Periodicity there.
    r: f64,
    /// The best-scoring key maximum, when a shorter period replaced it.
    longer: Option<(f64, f64)>,
    /// Shorter candidates (fractions of the best) that failed the rule.
    shorter: Vec<(f64, f64)>,
}

/// The period rule (module documentation) over the key maxima of `curve`:
/// the shortest key maximum that repeats at least [`MIN_SCORE`], that
/// `veto` does not reject, and whose dissimilarity is at most
/// [`PERIOD_RATIO`] times that of its own multiples (2…8 periods, or the
/// best maximum when it is one of them) plus [`PERIOD_SLACK`]; else the
/// best one.
fn choose(curve: &[f64], max_lag: usize, veto: impl Fn(f64) -> bool) -> Option<Choice> {
    let peaks = key_maxima(curve, max_lag);
    let n = curve.len() as f64;
    let &(best_lag, best_r) = peaks
        .iter()
        .min_by(|a, b| dissimilarity_bound(**a, n).total_cmp(&dissimilarity_bound(**b, n)))?;
    let mut shorter = Vec::new();
    for &(lag, r) in &peaks {
        if lag >= best_lag {
            break;
        }
        if r < MIN_SCORE {
            continue;
        }
        let mut reference: Option<f64> = None;
        for k in 2..=MAX_MULTIPLE {
            let center = k as f64 * lag;
            if center > max_lag as f64 {
                break;
            }
            let half = (LAG_WINDOW * center).min(0.25 * lag).max(1.0);
            if let Some((_, rk)) = curve.best_near(center, half) {
                reference = Some(reference.map_or(1.0 - rk, |d: f64| d.min(1.0 - rk)));
            }
            if (best_lag - center).abs() <= half {
                reference = Some(reference.map_or(1.0 - best_r, |d: f64| d.min(1.0 - best_r)));
            }
        }
        let Some(reference) = reference else { continue };
        if 1.0 - r <= PERIOD_RATIO * reference.max(0.0) + PERIOD_SLACK && !veto(lag) {
            // Failed candidates at fractions of the chosen period are its
            // harmonics; the rest are unrelated repeats.
            shorter.retain(|&(l, _): &(f64, f64)| related(l, lag));
            return Some(Choice {
                lag,
                r,
                longer: Some((best_lag, best_r)),
                shorter,
            });
        }
        shorter.push((lag, r));
    }
    shorter.retain(|&(l, _): &(f64, f64)| related(l, best_lag));
    Some(Choice {
        lag: best_lag,
        r: best_r,
        longer: None,
        shorter,
    })
}

/// An upper bound on the dissimilarity `1 − r` of a key maximum
/// `(lag, r)` in a record of `n` samples: the overlap compares about
/// `(n − lag)/lag` cycles, so the measured dissimilarity is uncertain by a
/// factor of about `√(lag/(n − lag))`. Candidates are ranked by this bound
/// so that a long lag compared over a sliver of the record does not win by
/// chance; on clean data (`r = 1`) it changes nothing.
fn dissimilarity_bound((lag, r): (f64, f64), n: f64) -> f64 {
    (1.0 - r).max(0.0) * (1.0 + (lag / (n - lag).max(1.0)).sqrt())
}

/// The joint period of a pool.
#[derive(Debug, Clone)]
struct Decision {
    /// Period, samples.
    lag: f64,
    /// The period rule's details (`None` when from the spectrum).
    choice: Option<Choice>,
}

fn decide(
    members: &[Member],
    lags: &[Option<Lags>],
    signals: &[Option<Vec<f64>>],
    det: &[Option<Detrended>],
    ctx: Context,
) -> Result<Decision> {
    let pooled = pool(members, lags, det);
    // A member inverted at a shorter lag (the mediolateral sway half a
    // stride later) shows that lag is not a period, however the pool
    // averages it with the DOFs that see both halves alike.
    let veto = |lag: f64| {
        members.iter().any(|m| {
            let l = if m.detrended {
                det[m.dof].as_ref().map(|d| &d.lags)
            } else {
                lags[m.dof].as_ref()
            };
            l.and_then(|l| l.best_near(lag, (LAG_WINDOW * lag).max(1.0)))
                .is_some_and(|(_, r)| r <= -MIN_SCORE)
        })
    };
    if let Some(c) = choose(&pooled.curve(), ctx.max_lag, veto) {
        return Ok(Decision {
            lag: c.lag,
            choice: Some(c),
        });
    }
    let used = member_signals(members, signals, det);
    let f = spectral_fundamental(&used, ctx.dt).ok_or_else(|| PolicyError::Aperiodic {
        reason: "no lag repeats the data and its spectrum is flat".into(),
    })?;
    if f * ctx.duration() < 1.0 {
        return Err(PolicyError::TooShort {
            reason: format!(
                "{:.3} s holds less than one period of the dominant {f:.3} Hz rhythm",
                ctx.duration()
            ),
        });
    }
    Ok(Decision {
        lag: 1.0 / (f * ctx.dt),
        choice: None,
    })
}

/// Scores every DOF at the joint period `lag` (samples), detrends the
/// drift-dominated ones, and returns each DOF's role and the new pool.
#[allow(clippy::too_many_arguments)]
fn classify(
    lag: f64,
    names: &[String],
    selected: &[bool],
    signals: &[Option<Vec<f64>>],
    lags: &[Option<Lags>],
    own: &[Option<Choice>],
    det: &mut [Option<Detrended>],
    ctx: Context,
) -> (Vec<DofPeriodicity>, Vec<Member>) {
    let window = (LAG_WINDOW * lag).max(1.0);
    let mut roles = Vec::with_capacity(names.len());
    let mut members = Vec::new();
    for (i, name) in names.iter().enumerate() {
        let (Some(x), Some(l)) = (signals[i].as_ref(), lags[i].as_ref()) else {
            roles.push(DofPeriodicity {
                name: name.clone(),
                role: DofRole::Excluded,
                exclusion: Some(if selected[i] {
                    Exclusion::Constant
                } else {
                    Exclusion::NotSelected
                }),
                score: 0.0,
                own_hz: None,
                own_score: 0.0,
                drift: 0.0,
                reason: "constant".into(),
            });
            continue;
        };
        let own_r = own[i].as_ref().map_or(0.0, |c| c.r);
        let own_hz = own[i].as_ref().map(|c| 1.0 / (c.lag * ctx.dt));
        let score_x = l.best_near(lag, window).map_or(0.0, |(_, r)| r);
        let (drift, trend_score) = match remove_moving_average(x, lag) {
            Some((y, drift)) if drift > MAX_DRIFT => {
                let yl = lags_of(&[&y]).pop();
                let s = yl
                    .as_ref()
                    .and_then(|yl| yl.best_near(lag, window))
                    .map_or(0.0, |(_, r)| r);
                det[i] = yl.map(|lags| Detrended { signal: y, lags });
                (drift, Some(s))
            }
            Some((_, drift)) => {
                det[i] = None;
                (drift, None)
            }
            None => {
                det[i] = None;
                (1.0, Some(0.0))
            }
        };
        let pct = 100.0 * drift;
        let (role, exclusion, score, reason) = match trend_score {
            Some(s) if !selected[i] => (
                DofRole::Excluded,
                Some(Exclusion::NotSelected),
                s,
                format!(
                    "not in frequency_from; a trend ({pct:.0} % of its variance slower than one period), score {s:.2} detrended"
                ),
            ),
            Some(s) if s >= MIN_SCORE && det[i].is_some() => (
                DofRole::Detrended,
                None,
                s,
                format!(
                    "trend: {pct:.0} % of its variance is slower than one period; used after removing a moving average over one period (score {s:.2})"
                ),
            ),
            Some(s) => (
                DofRole::Excluded,
                Some(Exclusion::Trend),
                s,
                format!(
                    "trend: {pct:.0} % of its variance is slower than one period, and what is left does not repeat (score {s:.2})"
                ),
            ),
            None if !selected[i] => (
                DofRole::Excluded,
                Some(Exclusion::NotSelected),
                score_x,
                format!("not in frequency_from (score {score_x:.2} at the joint period)"),
            ),
            None if score_x >= MIN_SCORE => (
                DofRole::Used,
                None,
                score_x,
                format!("periodic: score {score_x:.2} at the joint period"),
            ),
            None if own_r < MIN_SCORE => (
                DofRole::Excluded,
                Some(Exclusion::NoiseOnly),
                score_x,
                format!("noise only: no lag repeats it (best periodicity {own_r:.2})"),
            ),
            None => (
                DofRole::Excluded,
                Some(Exclusion::LowScore),
                score_x,
                format!(
                    "does not follow the joint period: score {score_x:.2}, below {MIN_SCORE}; its own rhythm is {:.3} Hz",
                    own_hz.unwrap_or(0.0)
                ),
            ),
        };
        match role {
            DofRole::Used => members.push(Member {
                dof: i,
                weight: score,
                detrended: false,
            }),
            DofRole::Detrended => members.push(Member {
                dof: i,
                weight: score,
                detrended: true,
            }),
            DofRole::Excluded => {}
        }
        roles.push(DofPeriodicity {
            name: name.clone(),
            role,
            exclusion,
            score,
            own_hz,
            own_score: own_r,
            drift,
            reason,
        });
    }
    (roles, members)
}

/// The refined frequency and how it was obtained.
struct Refined {
    hz: f64,
    method: Refinement,
    coherent: Option<f64>,
    cycle: Option<f64>,
}

fn refine(decision: &Decision, pooled: &Pool<'_>, used: &[&[f64]], ctx: Context) -> Refined {
    let duration = ctx.duration();
    let coarse = 1.0 / (decision.lag * ctx.dt);
    if decision.choice.is_none() {
        // Spectral peaks are within a fraction of a bin (1/duration).
        let half = (1.0 / duration).max(0.002 * coarse).min(0.45 * coarse);
        let hz = least_squares(used, ctx, coarse, half).unwrap_or(coarse);
        return Refined {
            hz,
            method: Refinement::Spectrum,
            coherent: Some(hz),
            cycle: None,
        };
    }
    let cycle_lag = cycle_period(pooled, decision.lag, ctx.max_lag).unwrap_or(decision.lag);
    let cycle = 1.0 / (cycle_lag * ctx.dt);
    let half = (0.3 / duration).max(0.005 * cycle).min(0.45 * cycle);
    let coherent = least_squares(used, ctx, cycle, half);
    match coherent {
        Some(f) if (f - cycle).abs() * duration <= COHERENCE_CYCLES => Refined {
            hz: f,
            method: Refinement::LeastSquares,
            coherent,
            cycle: Some(cycle),
        },
        _ => Refined {
            hz: cycle,
            method: Refinement::CycleLags,
            coherent,
            cycle: Some(cycle),
        },
    }
}

/// The period (samples) that best explains the pooled maxima near 1, 2, …
/// K periods from `lag`: a weighted line through the origin, the maxima
/// taken while they stay above half the first one's height (and above
/// [`MIN_SCORE`]), at most 8 of them (more would average the period over
/// spans that a pause or a turn breaks: on a 29-stride walk with a 2.3-s
/// stop, 64 multiples gave 0.916 Hz for 0.921 Hz).
fn cycle_period(pooled: &Pool<'_>, lag: f64, max_lag: usize) -> Option<f64> {
    let (l1, r1) = pooled.best_near(lag, (LAG_WINDOW * lag).max(1.0))?;
    let floor = (0.5 * r1).max(MIN_SCORE);
    let (mut num, mut den) = (r1.max(1e-6) * l1, r1.max(1e-6));
    let mut est = l1;
    if r1 < floor {
        return Some(est);
    }
    for k in 2..=MAX_MULTIPLE {
        let center = k as f64 * est;
        if center > max_lag as f64 {
            break;
        }
        let half = (LAG_WINDOW * center).min(0.25 * est).max(1.0);
        let Some((lk, rk)) = pooled.best_near(center, half) else {
            break;
        };
        if rk < floor {
            break;
        }
        let kf = k as f64;
        num += rk * kf * lk;
        den += rk * kf * kf;
        est = num / den;
    }
    Some(est)
}

/// Phase-coherent least-squares refinement within `center ± half` Hz.
fn least_squares(used: &[&[f64]], ctx: Context, center: f64, half: f64) -> Option<f64> {
    if used.is_empty() || !center.is_finite() || center <= 0.0 {
        return None;
    }
    let factor = ctx.n.div_ceil(REFINE_SAMPLES).max(1);
    let signals: Vec<Vec<f64>> = used.iter().map(|s| decimate(s, factor)).collect();
    let dt = ctx.dt * factor as f64;
    // Harmonics kept well below the refinement grid's Nyquist frequency.
    let harmonics = ((0.25 / dt) / center)
        .floor()
        .clamp(1.0, MAX_HARMONICS as f64) as usize;
    let model = HarmonicModel {
        signals: &signals,
        dt,
        harmonics,
    };
    Some(model.search(center, half, ctx.duration()).0)
}

/// What the report's alternatives are drawn from.
struct Evidence<'a> {
    decision: &'a Decision,
    pooled: &'a Pool<'a>,
    /// Final period, samples.
    lag: f64,
    periodicity: f64,
    members: &'a [Member],
    lags: &'a [Option<Lags>],
    own: &'a [Option<Choice>],
    names: &'a [String],
    ctx: Context,
}

/// Whether two periods are integer multiples of each other (within 3 %),
/// or equal.
fn related(a: f64, b: f64) -> bool {
    let ratio = if a > b { a / b } else { b / a };
    let k = ratio.round();
    (ratio - k).abs() <= RATIO_TOLERANCE * k
}

fn ordinal(k: usize) -> String {
    match k {
        2 => "2nd".into(),
        3 => "3rd".into(),
        k => format!("{k}th"),
    }
}

fn list(names: &[&str]) -> String {
    let quoted: Vec<String> = names.iter().map(|n| format!("`{n}`")).collect();
    quoted.join(", ")
}

fn alternatives(e: &Evidence<'_>) -> Vec<FrequencyCandidate> {
    let dt = e.ctx.dt;
    let hz = 1.0 / (e.lag * dt);
    let score_at = |lag: f64| {
        e.pooled
            .best_near(lag, (LAG_WINDOW * lag).max(1.0))
            .map_or(0.0, |(_, r)| r)
    };
    let mut out: Vec<FrequencyCandidate> = Vec::new();
    let mut push = |c: FrequencyCandidate| {
        let duplicate = out
            .iter()
            .any(|o| (o.hz / c.hz - 1.0).abs() <= RATIO_TOLERANCE);
        if !duplicate && (c.hz / hz - 1.0).abs() > RATIO_TOLERANCE && c.hz.is_finite() {
            out.push(c);
        }
    };
    // Harmonics: which used DOFs repeat after half or a third of a cycle.
    for k in 2..=3usize {
        let lag = e.lag / k as f64;
        if lag < 2.0 {
            continue;
        }
        let window = (LAG_WINDOW * lag).max(1.0);
        let (mut repeating, mut others) = (Vec::new(), Vec::new());
        for m in e.members {
            let r = e.lags[m.dof]
                .as_ref()
                .and_then(|l| l.best_near(lag, window))
                .map_or(0.0, |(_, r)| r);
            if r >= MIN_SCORE {
                repeating.push(e.names[m.dof].as_str());
            } else {
                others.push(e.names[m.dof].as_str());
            }
        }
        if repeating.is_empty() {
            continue;
        }
        let r = score_at(lag);
        let label = if k == 2 {
            "2nd harmonic: step frequency in a gait".to_string()
        } else {
            format!("{} harmonic", ordinal(k))
        };
        let reason = if others.is_empty() {
            format!(
                "every used DOF repeats after 1/{k} of a cycle, but less well (periodicity {r:.2} against {:.2}): the {k} parts of a cycle differ by more than the cycle-to-cycle variability",
                e.periodicity
            )
        } else {
            format!(
                "{} repeat after 1/{k} of a cycle, {} do not (pooled periodicity {r:.2} against {:.2}): the parts of a cycle differ, as the left and right steps of a stride do",
                list(&repeating),
                list(&others),
                e.periodicity
            )
        };
        push(FrequencyCandidate {
            hz: hz * k as f64,
            score: r,
            ratio: k as f64,
            kind: CandidateKind::Harmonic,
            label,
            reason,
        });
    }
    if let Some(c) = &e.decision.choice {
        if let Some((lag, r)) = c.longer {
            let k = (lag / e.lag).round().max(1.0);
            push(FrequencyCandidate {
                hz: 1.0 / (lag * dt),
                score: r,
                ratio: e.lag / lag,
                kind: CandidateKind::MultiplePeriod,
                label: format!("{k:.0} cycles"),
                reason: format!(
                    "a period of {k:.0} cycles repeats about as well (periodicity {r:.2} against {:.2} at one cycle): the difference is within the cycle-to-cycle variability",
                    c.r
                ),
            });
        }
        for &(lag, r) in &c.shorter {
            let k = (e.lag / lag).round().max(2.0) as usize;
            push(FrequencyCandidate {
                hz: 1.0 / (lag * dt),
                score: r,
                ratio: e.lag / lag,
                kind: CandidateKind::Harmonic,
                label: format!("{} harmonic", ordinal(k)),
                reason: format!(
                    "the cycle does not repeat after 1/{k} of it: periodicity {r:.2} there against {:.2}",
                    c.r
                ),
            });
        }
    }
    // Other repeats of the pool, and DOFs with a rhythm of their own.
    let floor = MIN_SCORE.max(0.5 * e.periodicity);
    for (lag, r) in key_maxima(&e.pooled.curve(), e.ctx.max_lag) {
        if r >= floor && !related(lag, e.lag) {
            push(FrequencyCandidate {
                hz: 1.0 / (lag * dt),
                score: r,
                ratio: e.lag / lag,
                kind: CandidateKind::Unrelated,
                label: "another repeat".into(),
                reason: format!(
                    "the used DOFs also repeat after {:.3} s (periodicity {r:.2}), which is not a multiple of the period",
                    lag * dt
                ),
            });
        }
    }
    for (i, c) in e.own.iter().enumerate() {
        let Some(c) = c else { continue };
        if c.r >= MIN_SCORE && !related(c.lag, e.lag) {
            push(FrequencyCandidate {
                hz: 1.0 / (c.lag * dt),
                score: score_at(c.lag),
                ratio: e.lag / c.lag,
                kind: CandidateKind::Unrelated,
                label: format!("own rhythm of `{}`", e.names[i]),
                reason: format!(
                    "`{}` alone repeats best at {:.3} Hz (periodicity {:.2})",
                    e.names[i],
                    1.0 / (c.lag * dt),
                    c.r
                ),
            });
        }
    }
    out.sort_by(|a, b| b.score.total_cmp(&a.score));
    out.truncate(MAX_ALTERNATIVES);
    out
}

/// Which DOFs the estimate may use; errors name an unknown DOF.
fn select(names: &[String], from: Option<&[String]>) -> Result<Vec<bool>> {
    let Some(from) = from else {
        return Ok(vec![true; names.len()]);
    };
    if from.is_empty() {
        return Err(PolicyError::Aperiodic {
            reason: "frequency_from names no DOF".into(),
        });
    }
    let mut selected = vec![false; names.len()];
    for name in from {
        match names.iter().position(|n| n == name) {
            Some(i) => selected[i] = true,
            None => {
                return Err(PolicyError::Aperiodic {
                    reason: format!(
                        "frequency_from names `{name}`, which is not a DOF of the demonstration (DOFs: {})",
                        names.join(", ")
                    ),
                });
            }
        }
    }
    Ok(selected)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo::{Demonstration, PreprocessOptions};
    use std::f64::consts::TAU;

    fn estimate(
        f: impl Fn(f64) -> Vec<f64>,
        dofs: usize,
        dt: f64,
        duration: f64,
    ) -> FrequencyEstimate {
        let times: Vec<f64> = (0..=(duration / dt) as usize)
            .map(|i| i as f64 * dt)
            .collect();
        let rows = times.iter().map(|&t| f(t)).collect();
        let names = (0..dofs).map(|i| format!("d{i}")).collect();
        let demo = Demonstration::new(names, times, rows).expect("valid");
        estimate_frequency(&demo.preprocess(&PreprocessOptions::default()).expect("ok"))
            .expect("periodic")
    }

    #[test]
    fn finds_the_fundamental_of_the_papers_fig2_signal() {
        // sin(2πt) + cos(6πt): the 3 Hz harmonic is as strong as the 1 Hz base.
        let e = estimate(
            |t| vec![(TAU * t).sin() + (3.0 * TAU * t).cos()],
            1,
            1e-3,
            10.0,
        );
        assert!((e.hz - 1.0).abs() < 1e-3, "{e:?}");
        assert!(e.periodicity > 0.999);
    }

    #[test]
    fn finds_a_base_weaker_than_its_second_harmonic() {
        let f0 = 1.37;
        let e = estimate(
            |t| vec![0.4 * (TAU * f0 * t).sin() + (2.0 * TAU * f0 * t + 0.3).sin()],
            1,
            5e-3,
            12.0,
        );
        assert!((e.hz - f0).abs() / f0 < 2e-3, "{e:?}");
    }

    #[test]
    fn multi_dof_with_drift_and_offsets() {
        let f0 = 0.83;
        let e = estimate(
            |t| {
                vec![
                    0.3 + 0.05 * t + (TAU * f0 * t).sin(),
                    -1.0 + 0.5 * (TAU * f0 * t + 1.0).sin().powi(3),
                    2.0,
                ]
            },
            3,
            1e-2,
            20.0,
        );
        assert!((e.hz - f0).abs() / f0 < 5e-3, "{e:?}");
    }

    #[test]
    fn short_records_of_under_two_periods_are_exact() {
        for &(f0, duration) in &[(1.0, 1.5), (1.0, 2.0), (0.7, 2.0), (2.3, 1.1)] {
            let e = estimate(|t| vec![(TAU * f0 * t).sin()], 1, 1e-3, duration);
            assert!(
                (e.hz - f0).abs() / f0 < 1e-4,
                "{f0} Hz over {duration} s: {e:?}"
            );
        }
    }

    #[test]
    fn noisy_signals_stay_within_half_a_percent() {
        let mut state = 7u64;
        let mut noise = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.6
        };
        let f0 = 0.93;
        let times: Vec<f64> = (0..6000).map(|i| i as f64 * 2e-3).collect();
        let rows = times
            .iter()
            .map(|&t| vec![(TAU * f0 * t).sin() + 0.5 * (2.0 * TAU * f0 * t).sin() + noise()])
            .collect();
        let demo = Demonstration::new(vec!["a".into()], times, rows).expect("ok");
        let e = estimate_frequency(&demo.preprocess(&PreprocessOptions::default()).expect("ok"))
            .expect("periodic");
        assert!((e.hz - f0).abs() / f0 < 5e-3, "{e:?}");
        assert!(e.periodicity < 0.99 && e.periodicity > 0.5, "{e:?}");
    }

    #[test]
    fn constant_data_is_aperiodic() {
        let times: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
        let demo = Demonstration::new(vec!["a".into()], times, vec![vec![1.0]; 100]).expect("ok");
        let err = estimate_frequency(&demo.preprocess(&PreprocessOptions::default()).expect("ok"));
        assert!(matches!(err, Err(PolicyError::Aperiodic { .. })));
    }
}
