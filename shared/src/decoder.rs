//! Streaming frame decoder: bytes in as they arrive, frames or counted errors out.
//!
//! The decoder keeps at most [`MAX_FRAME_LEN`] bytes. Every `0x00` ends a frame: an empty frame
//! (two delimiters in a row) is skipped silently, so a sender may prefix frames with a `0x00` to
//! resynchronise; anything else is either a [`Frame`] or one [`DecodeError`]. Bytes after an
//! overlong run are dropped up to the next delimiter, which then reports one
//! [`DecodeError::Oversize`].

use crate::frame::{
    Frame, LinkCounters, CRC16, MAX_FRAME_LEN, TAG_ACTUATE, TAG_CONFIGURE, TAG_ERROR, TAG_HELLO,
    TAG_SENSOR, TAG_STATUS,
};

/// Why a received frame was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecodeError {
    /// The COBS stuffing is invalid.
    Cobs,
    /// The frame is too short to hold a tag and a CRC.
    TooShort,
    /// The CRC does not match the content.
    Crc,
    /// The tag byte names no frame kind.
    UnknownTag(u8),
    /// The body does not decode as the tag's frame kind.
    Body(u8),
    /// More than [`MAX_FRAME_LEN`] bytes arrived without a delimiter.
    Oversize,
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DecodeError::Cobs => write!(f, "invalid COBS stuffing"),
            DecodeError::TooShort => write!(f, "frame shorter than tag + CRC"),
            DecodeError::Crc => write!(f, "CRC mismatch"),
            DecodeError::UnknownTag(t) => write!(f, "unknown frame tag 0x{t:02x}"),
            DecodeError::Body(t) => write!(f, "body of frame tag 0x{t:02x} does not decode"),
            DecodeError::Oversize => write!(f, "frame longer than {MAX_FRAME_LEN} bytes"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for DecodeError {}

impl DecodeError {
    /// Count this error in the matching field of `counters`.
    pub fn count(self, counters: &mut LinkCounters) {
        let field = match self {
            DecodeError::Cobs => &mut counters.bad_cobs,
            DecodeError::TooShort | DecodeError::Crc => &mut counters.bad_crc,
            DecodeError::UnknownTag(_) | DecodeError::Body(_) => &mut counters.bad_decode,
            DecodeError::Oversize => &mut counters.oversize,
        };
        *field = field.saturating_add(1);
    }
}

/// Accumulates bytes and yields decoded frames.
#[derive(Debug, Clone)]
pub struct FrameDecoder {
    buf: [u8; MAX_FRAME_LEN],
    len: usize,
    overflowed: bool,
}

impl Default for FrameDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameDecoder {
    /// An empty decoder.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_FRAME_LEN],
            len: 0,
            overflowed: false,
        }
    }

    /// Bytes of the current partial frame.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Take one byte; returns a result when the byte ends a non-empty frame.
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame, DecodeError>> {
        self.take(&mut &[byte][..])
    }

    /// Take bytes from the front of `input` up to the end of the next non-empty frame, and return
    /// that frame's result; `input` is left at the bytes after it. Returns `None` once `input` is
    /// used up without ending a frame (the partial frame is kept for the next call). Runs
    /// between delimiters are copied in bulk.
    pub fn take(&mut self, input: &mut &[u8]) -> Option<Result<Frame, DecodeError>> {
        loop {
            let bytes: &[u8] = input;
            let Some(end) = bytes.iter().position(|&b| b == 0) else {
                self.extend(bytes);
                *input = &[];
                return None;
            };
            let (run, rest) = bytes.split_at(end);
            self.extend(run);
            *input = rest.get(1..).unwrap_or(&[]);
            if let Some(result) = self.end_frame() {
                return Some(result);
            }
        }
    }

    /// Take a slice of bytes, calling `on_frame` with every result in order.
    pub fn feed(&mut self, mut bytes: &[u8], mut on_frame: impl FnMut(Result<Frame, DecodeError>)) {
        while let Some(result) = self.take(&mut bytes) {
            on_frame(result);
        }
    }

    /// Append a run of non-delimiter bytes; what does not fit marks the frame overlong.
    fn extend(&mut self, run: &[u8]) {
        if run.is_empty() || self.overflowed {
            return;
        }
        let room = self.buf.get_mut(self.len..).unwrap_or_default();
        let n = run.len().min(room.len());
        if let (Some(dst), Some(src)) = (room.get_mut(..n), run.get(..n)) {
            dst.copy_from_slice(src);
        }
        self.len += n;
        self.overflowed = n < run.len();
    }

    /// A delimiter arrived: the result of the frame it ends, `None` for an empty one.
    fn end_frame(&mut self) -> Option<Result<Frame, DecodeError>> {
        let overflowed = core::mem::replace(&mut self.overflowed, false);
        let len = core::mem::replace(&mut self.len, 0);
        if overflowed {
            return Some(Err(DecodeError::Oversize));
        }
        if len == 0 {
            return None;
        }
        let stuffed = self.buf.get_mut(..len)?;
        Some(decode_stuffed(stuffed))
    }
}

/// Decode one COBS-stuffed frame (without its delimiter) in place.
fn decode_stuffed(stuffed: &mut [u8]) -> Result<Frame, DecodeError> {
    let n = corncobs::decode_in_place(stuffed).map_err(|_| DecodeError::Cobs)?;
    let payload = stuffed.get(..n).ok_or(DecodeError::Cobs)?;
    if payload.len() < 3 {
        return Err(DecodeError::TooShort);
    }
    let (content, crc_bytes) = payload.split_at(payload.len() - 2);
    let crc = match crc_bytes {
        [lo, hi] => u16::from_le_bytes([*lo, *hi]),
        _ => return Err(DecodeError::TooShort),
    };
    if CRC16.checksum(content) != crc {
        return Err(DecodeError::Crc);
    }
    let (&tag, body) = content.split_first().ok_or(DecodeError::TooShort)?;
    let bad = |_| DecodeError::Body(tag);
    let frame = match tag {
        TAG_HELLO => Frame::Hello(from_exact(body).map_err(bad)?),
        TAG_CONFIGURE => Frame::Configure(from_exact(body).map_err(bad)?),
        TAG_SENSOR => Frame::Sensor(from_exact(body).map_err(bad)?),
        TAG_ACTUATE => Frame::Actuate(from_exact(body).map_err(bad)?),
        TAG_STATUS => Frame::Status(from_exact(body).map_err(bad)?),
        TAG_ERROR => Frame::Error(from_exact(body).map_err(bad)?),
        other => return Err(DecodeError::UnknownTag(other)),
    };
    Ok(frame)
}

/// Postcard-decode `T` from all of `body`: trailing bytes are an error, not ignored.
fn from_exact<'a, T: serde::Deserialize<'a>>(body: &'a [u8]) -> Result<T, postcard::Error> {
    let (value, rest) = postcard::take_from_bytes(body)?;
    if rest.is_empty() {
        Ok(value)
    } else {
        Err(postcard::Error::DeserializeBadEncoding)
    }
}
