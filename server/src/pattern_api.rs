//! `motion.v1.PatternService`: fitting (off the async runtime, with
//! progress) and the pattern library.

use std::sync::atomic::Ordering;

use motion_policy::{Pattern, PolicyError, fit_with_progress};
use motion_proto::v1::{self, pattern_service_server::PatternService};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use crate::convert::{self, fit_options, parameters_json};
use crate::error::{ServiceError, ServiceResult};
use crate::library;
use crate::paging::{Page, page_size};
use crate::state::AppState;
use crate::validate;

/// The pattern service.
#[derive(Debug, Clone)]
pub struct PatternApi {
    state: AppState,
}

impl PatternApi {
    /// A service over `state`.
    pub fn new(state: AppState) -> Self {
        Self { state }
    }
}

type FitStream = ReceiverStream<Result<v1::FitPatternResponse, Status>>;

fn progress(stage: &str, fraction: f64) -> v1::FitPatternResponse {
    v1::FitPatternResponse {
        event: Some(v1::fit_pattern_response::Event::Progress(v1::FitProgress {
            stage: stage.into(),
            fraction,
        })),
    }
}

#[tonic::async_trait]
impl PatternService for PatternApi {
    type FitPatternStream = FitStream;

    #[tracing::instrument(skip_all, fields(demonstration = %request.get_ref().demonstration, library = %request.get_ref().library))]
    async fn fit_pattern(
        &self,
        request: Request<v1::FitPatternRequest>,
    ) -> Result<Response<FitStream>, Status> {
        let caller = crate::auth::caller(&request)?;
        let req = request.into_inner();
        validate::name("demonstration", &req.demonstration)?;
        validate::name("library", &req.library)?;
        caller.note(
            format!(
                "pattern {} from demonstration {}",
                req.library, req.demonstration
            ),
            "",
        );
        let params = req.parameters.unwrap_or_default();
        let opts = fit_options(&params)?;
        let permit = self.state.fits.clone().try_acquire_owned().map_err(|_| {
            ServiceError::ResourceExhausted(format!(
                "{} fits are already running; retry later",
                self.state.config.max_concurrent_fits
            ))
        })?;
        let loaded = self
            .state
            .storage
            .load_demo(&req.demonstration)
            .await
            .map_err(ServiceError::from)?;
        let (_, demo) = loaded.ok_or(ServiceError::NotFound {
            kind: "demonstration",
            name: req.demonstration.clone(),
        })?;
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        let state = self.state.clone();
        let params_json = parameters_json(&params);
        let method = opts.method;
        tokio::spawn(async move {
            let started = std::time::Instant::now();
            let _permit = permit;
            let progress_tx = tx.clone();
            let stop = state.shutting_down.clone();
            // The fit runs on the blocking pool; progress crosses back over
            // the channel, and a closed channel (client gone) or a stopping
            // daemon cancels it at the next progress point.
            let fitted = tokio::task::spawn_blocking(move || {
                let mut last = (String::new(), -1.0f64);
                fit_with_progress(&demo, &opts, &mut |stage, fraction| {
                    if stop.load(Ordering::Relaxed) || progress_tx.is_closed() {
                        return false;
                    }
                    if stage != last.0 || fraction - last.1 >= 0.05 {
                        last = (stage.to_string(), fraction);
                        let _ = progress_tx.try_send(Ok(progress(stage, fraction)));
                    }
                    true
                })
            })
            .await;
            let result: ServiceResult<v1::PatternInfo> = async {
                let fitted = fitted.map_err(|e| ServiceError::Internal(format!("fit task: {e}")))??;
                let _ = tx.send(Ok(progress("store", 0.0))).await;
                let record = state
                    .storage
                    .insert_pattern(&req.library, &req.demonstration, &params_json, &fitted.pattern)
                    .await?;
                tracing::info!(library = %record.library, version = record.version, "pattern stored");
                Ok((&record).into())
            }
            .await;
            let outcome = match &result {
                Ok(_) => crate::metrics::FitResult::Ok,
                Err(ServiceError::Cancelled | ServiceError::Policy(PolicyError::Cancelled)) => {
                    crate::metrics::FitResult::Cancelled
                }
                Err(_) => crate::metrics::FitResult::Error,
            };
            crate::metrics::fit_finished(method, outcome, started.elapsed().as_secs_f64());
            let msg = result.map(|info| v1::FitPatternResponse {
                event: Some(v1::fit_pattern_response::Event::Pattern(info)),
            });
            let _ = tx.send(msg.map_err(Status::from)).await;
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    #[tracing::instrument(skip_all)]
    async fn get_pattern(
        &self,
        request: Request<v1::GetPatternRequest>,
    ) -> Result<Response<v1::GetPatternResponse>, Status> {
        let sel = convert::pattern_sel(request.get_ref().pattern.as_ref(), "pattern")?;
        let record = library::resolve(&self.state.storage, &sel).await?;
        Ok(Response::new(v1::GetPatternResponse {
            pattern: Some((&record).into()),
            pattern_json: record.pattern.to_json(),
        }))
    }

    #[tracing::instrument(skip_all)]
    async fn list_patterns(
        &self,
        request: Request<v1::ListPatternsRequest>,
    ) -> Result<Response<v1::ListPatternsResponse>, Status> {
        let req = request.into_inner();
        if !req.library.is_empty() {
            validate::name("library", &req.library)?;
        }
        let after = if req.page_token.is_empty() {
            (String::new(), 0)
        } else {
            let (lib, v) = req
                .page_token
                .rsplit_once('@')
                .and_then(|(l, v)| Some((l.to_string(), v.parse::<u32>().ok()?)))
                .ok_or_else(|| {
                    ServiceError::invalid("page_token", "not a token from a previous page")
                })?;
            (lib, v)
        };
        let size = page_size(req.page_size);
        let rows = self
            .state
            .storage
            .list_patterns((&after.0, after.1), size + 1, &req.library)
            .await
            .map_err(ServiceError::from)?;
        let page = Page::of(rows, size, |p| format!("{}@{}", p.library, p.version));
        Ok(Response::new(v1::ListPatternsResponse {
            patterns: page.items.iter().map(Into::into).collect(),
            next_page_token: page.next_token,
        }))
    }

    #[tracing::instrument(skip_all)]
    async fn delete_pattern(
        &self,
        request: Request<v1::DeletePatternRequest>,
    ) -> Result<Response<v1::DeletePatternResponse>, Status> {
        let caller = crate::auth::caller(&request)?;
        let req = request.into_inner();
        let sel = convert::pattern_sel(req.pattern.as_ref(), "pattern")?;
        caller.note(format!("pattern {sel}"), "");
        let deleted = library::delete(&self.state.storage, &sel, req.all_versions).await?;
        tracing::info!(pattern = %sel, deleted, "pattern deleted");
        Ok(Response::new(v1::DeletePatternResponse { deleted }))
    }

    #[tracing::instrument(skip_all)]
    async fn export_pattern(
        &self,
        request: Request<v1::ExportPatternRequest>,
    ) -> Result<Response<v1::ExportPatternResponse>, Status> {
        let sel = convert::pattern_sel(request.get_ref().pattern.as_ref(), "pattern")?;
        let record = library::resolve(&self.state.storage, &sel).await?;
        Ok(Response::new(v1::ExportPatternResponse {
            pattern_json: record.pattern.to_json(),
        }))
    }

    #[tracing::instrument(skip_all)]
    async fn import_pattern(
        &self,
        request: Request<v1::ImportPatternRequest>,
    ) -> Result<Response<v1::ImportPatternResponse>, Status> {
        let caller = crate::auth::caller(&request)?;
        let req = request.into_inner();
        validate::name("library", &req.library)?;
        caller.note(format!("pattern {}", req.library), "");
        let pattern = Pattern::from_json(&req.pattern_json)
            .map_err(|e| ServiceError::invalid("pattern_json", e.to_string()))?;
        let record = self
            .state
            .storage
            .insert_pattern(&req.library, "", "", &pattern)
            .await
            .map_err(ServiceError::from)?;
        Ok(Response::new(v1::ImportPatternResponse {
            pattern: Some((&record).into()),
        }))
    }
}
