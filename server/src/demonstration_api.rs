//! `motion.v1.DemonstrationService`: thin handlers over storage.

use motion_policy::Demonstration;
use motion_proto::v1::{self, demonstration_service_server::DemonstrationService};
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

use crate::error::{ServiceError, ServiceResult};
use crate::paging::{Page, page_size};
use crate::state::AppState;
use crate::validate;

/// The demonstration service.
#[derive(Debug, Clone)]
pub struct DemonstrationApi {
    state: AppState,
}

impl DemonstrationApi {
    /// A service over `state`.
    pub fn new(state: AppState) -> Self {
        Self { state }
    }

    async fn upload(
        &self,
        mut stream: Streaming<v1::UploadDemonstrationRequest>,
    ) -> ServiceResult<v1::DemonstrationInfo> {
        use v1::upload_demonstration_request::Part;
        let cfg = &self.state.config;
        let _permit = self
            .state
            .uploads
            .clone()
            .try_acquire_owned()
            .map_err(|_| {
                ServiceError::ResourceExhausted(format!(
                    "{} uploads are already running; retry later",
                    cfg.max_concurrent_uploads
                ))
            })?;
        let idle = std::time::Duration::from_secs_f64(cfg.upload_idle_timeout_s);
        // The next message, or the end of an upload that stalled for
        // `idle` (its buffers are freed when this returns).
        let mut next =
            async || {
                tokio::time::timeout(idle, stream.next()).await.map_err(|_| {
                ServiceError::IdleTimeout(format!(
                    "no upload message for {} s; the upload was ended and nothing was stored",
                    cfg.upload_idle_timeout_s
                ))
            })
            };
        let header = match next().await? {
            Some(Ok(v1::UploadDemonstrationRequest {
                part: Some(Part::Header(h)),
            })) => h,
            Some(Ok(_)) => {
                return Err(ServiceError::invalid(
                    "header",
                    "the first message must be the header",
                ));
            }
            Some(Err(e)) => return Err(ServiceError::stream(&e)),
            // As without a completion below: a clean end is answered.
            None => {
                return Err(ServiceError::invalid(
                    "header",
                    "the upload ended before its header; nothing was stored",
                ));
            }
        };
        validate::demo_header(&header, cfg)?;
        let n = header.dof_names.len();
        if self.state.storage.demo_info(&header.name).await?.is_some() {
            return Err(ServiceError::AlreadyExists {
                kind: "demonstration",
                name: header.name,
            });
        }

        let mut times = Vec::new();
        let mut columns = vec![Vec::new(); n];
        let mut complete = None;
        while let Some(msg) = next().await? {
            // A broken stream (client gone) stores nothing.
            let msg = msg.map_err(|e| ServiceError::stream(&e))?;
            if complete.is_some() {
                return Err(ServiceError::invalid(
                    "complete",
                    "must be the last message",
                ));
            }
            let chunk = match msg.part {
                Some(Part::Chunk(c)) => c,
                Some(Part::Header(_)) => return Err(ServiceError::invalid("header", "sent twice")),
                Some(Part::Complete(c)) => {
                    complete = Some(c.total_samples);
                    continue;
                }
                None => continue,
            };
            validate::sample_chunk(&chunk, n, times.len(), cfg)?;
            times.extend_from_slice(&chunk.times);
            for row in chunk.values.chunks_exact(n) {
                for (c, v) in columns.iter_mut().zip(row) {
                    c.push(*v);
                }
            }
        }
        // The stream may also end cleanly when a client is killed: only an
        // explicit completion with the right count commits.
        match complete {
            None => {
                return Err(ServiceError::invalid(
                    "complete",
                    "the upload ended without its completion message; nothing was stored",
                ));
            }
            Some(total) if total != times.len() as u64 => {
                return Err(ServiceError::invalid(
                    "complete.total_samples",
                    format!(
                        "{total} announced, {} received; nothing was stored",
                        times.len()
                    ),
                ));
            }
            Some(_) => {}
        }
        let demo = Demonstration::from_columns(header.dof_names.clone(), times, columns)?;
        let units = if header.units.is_empty() {
            vec!["rad".to_string(); n]
        } else {
            header.units.clone()
        };
        match self
            .state
            .storage
            .insert_demo(&header.name, &units, &header.tags, &header.source, &demo)
            .await?
        {
            Some(info) => {
                tracing::info!(name = %info.name, samples = info.samples, dofs = n, "demonstration stored");
                Ok((&info).into())
            }
            None => Err(ServiceError::AlreadyExists {
                kind: "demonstration",
                name: header.name,
            }),
        }
    }
}

type ChunkStream = ReceiverStream<Result<v1::GetDemonstrationResponse, Status>>;

#[tonic::async_trait]
impl DemonstrationService for DemonstrationApi {
    #[tracing::instrument(skip_all)]
    async fn upload_demonstration(
        &self,
        request: Request<Streaming<v1::UploadDemonstrationRequest>>,
    ) -> Result<Response<v1::UploadDemonstrationResponse>, Status> {
        let caller = crate::auth::caller(&request)?;
        let uploaded = self.upload(request.into_inner()).await;
        crate::metrics::upload_answered(
            uploaded.is_ok(),
            uploaded
                .as_ref()
                .map_or(0, |i| i.samples * (1 + i.dof_names.len() as u64)),
        );
        let info = uploaded?;
        caller.note(format!("demonstration {}", info.name), "");
        Ok(Response::new(v1::UploadDemonstrationResponse {
            demonstration: Some(info),
        }))
    }

    type GetDemonstrationStream = ChunkStream;

    #[tracing::instrument(skip_all, fields(name = %request.get_ref().name))]
    async fn get_demonstration(
        &self,
        request: Request<v1::GetDemonstrationRequest>,
    ) -> Result<Response<Self::GetDemonstrationStream>, Status> {
        use v1::get_demonstration_response::Part;
        let req = request.into_inner();
        validate::name("name", &req.name)?;
        let chunk = match req.chunk_samples {
            0 => 10_000,
            c => c.min(100_000) as usize,
        };
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        if !req.include_samples {
            let info = self
                .state
                .storage
                .demo_info(&req.name)
                .await
                .map_err(ServiceError::from)?;
            let info = info.ok_or(ServiceError::NotFound {
                kind: "demonstration",
                name: req.name,
            })?;
            let _ = tx
                .send(Ok(v1::GetDemonstrationResponse {
                    part: Some(Part::Info((&info).into())),
                }))
                .await;
            return Ok(Response::new(ReceiverStream::new(rx)));
        }
        let loaded = self
            .state
            .storage
            .load_demo(&req.name)
            .await
            .map_err(ServiceError::from)?;
        let (info, demo) = loaded.ok_or(ServiceError::NotFound {
            kind: "demonstration",
            name: req.name,
        })?;
        tokio::spawn(async move {
            if tx
                .send(Ok(v1::GetDemonstrationResponse {
                    part: Some(Part::Info((&info).into())),
                }))
                .await
                .is_err()
            {
                return;
            }
            let n = demo.dof_names().len();
            let mut start = 0;
            while start < demo.len() {
                let end = (start + chunk).min(demo.len());
                let mut values = Vec::with_capacity((end - start) * n);
                for i in start..end {
                    for c in demo.columns() {
                        values.push(c[i]);
                    }
                }
                let msg = v1::SampleChunk {
                    times: demo.times()[start..end].to_vec(),
                    values,
                };
                // A failed send means the client left.
                if tx
                    .send(Ok(v1::GetDemonstrationResponse {
                        part: Some(Part::Chunk(msg)),
                    }))
                    .await
                    .is_err()
                {
                    return;
                }
                start = end;
            }
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    #[tracing::instrument(skip_all)]
    async fn list_demonstrations(
        &self,
        request: Request<v1::ListDemonstrationsRequest>,
    ) -> Result<Response<v1::ListDemonstrationsResponse>, Status> {
        let req = request.into_inner();
        let size = page_size(req.page_size);
        let rows = self
            .state
            .storage
            .list_demos(&req.page_token, size + 1, &req.name_prefix, &req.tag)
            .await
            .map_err(ServiceError::from)?;
        let page = Page::of(rows, size, |d| d.name.clone());
        Ok(Response::new(v1::ListDemonstrationsResponse {
            demonstrations: page.items.iter().map(Into::into).collect(),
            next_page_token: page.next_token,
        }))
    }

    #[tracing::instrument(skip_all, fields(name = %request.get_ref().name))]
    async fn delete_demonstration(
        &self,
        request: Request<v1::DeleteDemonstrationRequest>,
    ) -> Result<Response<v1::DeleteDemonstrationResponse>, Status> {
        let caller = crate::auth::caller(&request)?;
        let name = request.into_inner().name;
        validate::name("name", &name)?;
        caller.note(format!("demonstration {name}"), "");
        if !self
            .state
            .storage
            .delete_demo(&name)
            .await
            .map_err(ServiceError::from)?
        {
            return Err(ServiceError::NotFound {
                kind: "demonstration",
                name,
            }
            .into());
        }
        tracing::info!(%name, "demonstration deleted");
        Ok(Response::new(v1::DeleteDemonstrationResponse {}))
    }
}
