//! The codec of every generated client and server: prost's, except that a
//! message that is not valid protobuf is INVALID_ARGUMENT, not INTERNAL.
//!
//! tonic-prost answers a request it cannot decode with INTERNAL (as gRPC's
//! own implementations do); for this API INTERNAL means the daemon failed,
//! and a malformed request is the client's mistake (found by
//! `tests/fuzz_rpc.rs`: every RPC answered INTERNAL to mutated bytes). A
//! client decoding a malformed response gets INVALID_ARGUMENT too.

use std::marker::PhantomData;

use tonic::codec::{BufferSettings, Codec, DecodeBuf, Decoder};
use tonic::{Code, Status};
use tonic_prost::{ProstDecoder, ProstEncoder};

/// [`tonic_prost::ProstCodec`] with decoding failures as INVALID_ARGUMENT.
#[derive(Debug, Clone)]
pub struct WireCodec<T, U> {
    _pd: PhantomData<(T, U)>,
}

impl<T, U> Default for WireCodec<T, U> {
    fn default() -> Self {
        Self { _pd: PhantomData }
    }
}

impl<T, U> Codec for WireCodec<T, U>
where
    T: prost::Message + Send + 'static,
    U: prost::Message + Default + Send + 'static,
{
    type Encode = T;
    type Decode = U;
    type Encoder = ProstEncoder<T>;
    type Decoder = WireDecoder<U>;

    fn encoder(&mut self) -> Self::Encoder {
        ProstEncoder::default()
    }

    fn decoder(&mut self) -> Self::Decoder {
        WireDecoder(ProstDecoder::default())
    }
}

/// prost's decoder; a message that does not decode is INVALID_ARGUMENT.
#[derive(Debug, Clone)]
pub struct WireDecoder<U>(ProstDecoder<U>);

impl<U: prost::Message + Default> Decoder for WireDecoder<U> {
    type Item = U;
    type Error = Status;

    fn decode(&mut self, src: &mut DecodeBuf<'_>) -> Result<Option<U>, Status> {
        self.0.decode(src).map_err(|e| match e.code() {
            // prost's only failure: the bytes are not a valid message.
            Code::Internal => Status::invalid_argument(format!(
                "{} (the message is not valid protobuf for this RPC)",
                e.message()
            )),
            _ => e,
        })
    }

    fn buffer_settings(&self) -> BufferSettings {
        self.0.buffer_settings()
    }
}
