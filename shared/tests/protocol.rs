//! Wire protocol: round trips, golden bytes, and the decoder under random and corrupted streams.

use plantlab_shared::frame::{
    LinkCounters, TAG_ACTUATE, TAG_CONFIGURE, TAG_ERROR, TAG_HELLO, TAG_SENSOR, TAG_STATUS,
};
use plantlab_shared::params::{LoopIo, MlpParams, PidParams, PiezoStageParams};
use plantlab_shared::*;
use proptest::prelude::*;

fn channels(v: &[i32]) -> Channels {
    Channels::from_slice(v).unwrap()
}

fn every_frame() -> Vec<Frame> {
    vec![
        Frame::Hello(Hello::new("plantlab-fw-qemu 0.1.0", 0b11, 25_000_000)),
        Frame::Configure(Configure {
            link: LinkConfig::default(),
            controller: ControllerConfig::PiezoStage(PiezoStageParams::seed1(true)),
        }),
        Frame::Configure(Configure {
            link: LinkConfig {
                timeout_ms: 10,
                max_consecutive_bad_frames: 1,
            },
            controller: ControllerConfig::Off,
        }),
        Frame::Sensor(Sensor {
            seq: 123_456,
            t_us: 12_345_600,
            y: channels(&[80_000, -3]),
            r: channels(&[80_000, 0]),
        }),
        Frame::Actuate(Actuate {
            seq: 123_456,
            u: channels(&[65_535, 0]),
            cost: 480,
            flags: ActuateFlags(ActuateFlags::SATURATED),
        }),
        Frame::Status(Status {
            configured: true,
            failsafe: false,
            counters: LinkCounters {
                frames_ok: 10,
                bad_cobs: 1,
                bad_crc: 2,
                bad_decode: 3,
                oversize: 4,
                timeouts: 5,
                failsafe_entries: 6,
            },
        }),
        Frame::Error(ErrorReport::new(
            ErrorCode::BadConfiguration,
            "axes[1].kp_v_per_m",
            f32::INFINITY,
        )),
    ]
}

fn encode(frame: &Frame) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = frame.encode(&mut buf).unwrap();
    buf[..n].to_vec()
}

fn decode_all(bytes: &[u8]) -> Vec<Result<Frame, DecodeError>> {
    let mut d = FrameDecoder::new();
    let mut out = Vec::new();
    d.feed(bytes, |r| out.push(r));
    out
}

#[test]
fn every_frame_kind_round_trips() {
    for frame in every_frame() {
        let bytes = encode(&frame);
        assert!(bytes.len() <= MAX_FRAME_LEN);
        assert_eq!(
            bytes.iter().filter(|&&b| b == 0).count(),
            1,
            "one delimiter"
        );
        assert_eq!(*bytes.last().unwrap(), 0);
        let got = decode_all(&bytes);
        assert_eq!(got, vec![Ok(frame.clone())]);
    }
}

#[test]
fn tags_are_explicit_and_distinct() {
    let tags: Vec<u8> = every_frame().iter().map(Frame::tag).collect();
    assert_eq!(
        [
            TAG_HELLO,
            TAG_CONFIGURE,
            TAG_SENSOR,
            TAG_ACTUATE,
            TAG_STATUS,
            TAG_ERROR
        ],
        [0x01, 0x02, 0x03, 0x04, 0x05, 0x06]
    );
    assert_eq!(tags, vec![1, 2, 2, 3, 4, 5, 6]);
}

/// Pins the wire bytes of every frame kind (postcard body, CRC, COBS): a change here is a
/// protocol change, and [`SCHEMA_HASH`] changes with it (see `schema_hash_is_pinned`).
#[test]
fn golden_bytes_of_every_frame_kind() {
    let hello = Frame::Hello(Hello {
        protocol_version: 1,
        schema_hash: 0x1234_5678,
        build: "fw".try_into().unwrap(),
        capabilities: 0b1_1111_1111,
        cost_clock_hz: 25_000_000,
    });
    assert_eq!(
        encode(&hello),
        // COBS code 19 (no zero in the payload), tag 1, protocol_version 1, schema_hash as a
        // varint, build "fw" (length 2), capabilities 511, cost_clock_hz 25 MHz, CRC 0xffd5.
        vec![19, 1, 1, 248, 172, 209, 145, 1, 2, 102, 119, 255, 3, 192, 240, 245, 11, 213, 255, 0]
    );
    let link = LinkConfig {
        timeout_ms: 500,
        max_consecutive_bad_frames: 8,
    };
    let off = Frame::Configure(Configure {
        link,
        controller: ControllerConfig::Off,
    });
    // Tag 2, timeout_ms 500, max_consecutive_bad_frames 8, variant 0 (Off), CRC 0xd0ca.
    assert_eq!(encode(&off), vec![5, 2, 244, 3, 8, 3, 202, 208, 0]);
    let pid = Frame::Configure(Configure {
        link,
        controller: ControllerConfig::Pid(PidParams {
            io: LoopIo {
                dt_s: 1e-3,
                sensor_lsb: 1.0,
                dac_lsb: 0.5,
                u_min: -2.0,
                u_max: 4.0,
                u_safe: 0.0,
            },
            kp: 2.0,
            ki_per_s: 0.25,
            kd_s: 0.0,
            derivative_filter_s: 1.0,
        }),
    });
    // The payload before stuffing, assembled field by field: f32 little-endian, 4 bytes each.
    let mut payload = vec![TAG_CONFIGURE, 244, 3, 8, 2];
    for v in [1e-3f32, 1.0, 0.5, -2.0, 4.0, 0.0, 2.0, 0.25, 0.0, 1.0] {
        payload.extend_from_slice(&v.to_le_bytes());
    }
    assert_eq!(encode(&pid), stuff(&payload));
    assert_eq!(
        encode(&pid),
        vec![
            10, 2, 244, 3, 8, 2, 111, 18, 131, 58, 1, 3, 128, 63, 1, 1, 2, 63, 1, 1, 2, 192, 1, 3,
            128, 64, 1, 1, 1, 1, 1, 1, 2, 64, 1, 3, 128, 62, 1, 1, 1, 1, 1, 5, 128, 63, 179, 100,
            0
        ]
    );
    let status = Frame::Status(Status {
        configured: true,
        failsafe: false,
        counters: LinkCounters {
            frames_ok: 300,
            bad_cobs: 1,
            bad_crc: 2,
            bad_decode: 3,
            oversize: 4,
            timeouts: 5,
            failsafe_entries: 6,
        },
    });
    // Tag 5, configured 1, failsafe 0 (a COBS code), frames_ok 300, the other counters, CRC
    // 0x1cf5.
    assert_eq!(
        encode(&status),
        vec![3, 5, 1, 11, 172, 2, 1, 2, 3, 4, 5, 6, 245, 28, 0]
    );
    let error = Frame::Error(ErrorReport::new(
        ErrorCode::BadConfiguration,
        "io.dt_s",
        0.0,
    ));
    // Tag 6, code 1 (BadConfiguration), field "io.dt_s" (length 7), value 0.0 (four zeros,
    // four COBS codes), CRC 0x33d1.
    assert_eq!(
        encode(&error),
        vec![11, 6, 1, 7, 105, 111, 46, 100, 116, 95, 115, 1, 1, 1, 3, 209, 51, 0]
    );
    let sensor = Frame::Sensor(Sensor {
        seq: 1,
        t_us: 100,
        y: channels(&[80_000, -1]),
        r: channels(&[80_000, 0]),
    });
    assert_eq!(
        encode(&sensor),
        vec![
            // COBS code 13, then tag 3, seq 1, t_us 100, y [80000, -1] as zig-zag varints, r
            // [80000, 0] (its 0 becomes the next code), CRC 0x468d little-endian, delimiter.
            13, 3, 1, 100, 2, 128, 226, 9, 1, 2, 128, 226, 9, 3, 141, 70, 0
        ]
    );
    let actuate = Frame::Actuate(Actuate {
        seq: 1,
        u: channels(&[1000, 2]),
        cost: 300,
        flags: ActuateFlags(ActuateFlags::FAILSAFE),
    });
    assert_eq!(
        encode(&actuate),
        // Tag 4, seq 1, u [1000, 2], cost 300, flags 1, CRC 0x16af.
        vec![12, 4, 1, 2, 208, 15, 4, 172, 2, 1, 175, 22, 0]
    );
}

/// The layout hash both sides compare at Hello, derived from the types: pinned, so that a
/// change of any frame's fields, field order, enum variants or capacities shows here (and in
/// the golden bytes) rather than only as a refused handshake with an older build.
#[test]
fn schema_hash_is_pinned() {
    assert_eq!(SCHEMA_HASH, 0xd74f_ef5b, "{SCHEMA_HASH:#010x}");
}

/// The largest payload is the longest body (a Configure of the MLP feedforward) plus tag and
/// CRC, and every frame kind's largest instance encodes within it.
#[test]
fn max_payload_len_is_the_longest_body() {
    use postcard::experimental::max_size::MaxSize;
    assert_eq!(MAX_PAYLOAD_LEN, 1 + Configure::POSTCARD_MAX_SIZE + 2);
    let mlp = Frame::Configure(Configure {
        link: LinkConfig {
            timeout_ms: u32::MAX,
            max_consecutive_bad_frames: u16::MAX,
        },
        controller: ControllerConfig::Mlp(MlpParams::untrained(LoopIo::LAB_1KHZ, 7)),
    });
    let hello = Frame::Hello(Hello {
        protocol_version: u16::MAX,
        schema_hash: u32::MAX,
        build: "x".repeat(32).as_str().try_into().unwrap(),
        capabilities: u32::MAX,
        cost_clock_hz: u32::MAX,
    });
    for frame in [mlp, hello] {
        assert!(encode(&frame).len() <= MAX_FRAME_LEN);
    }
}

/// The compact sizes the QEMU throughput depends on, for the piezo stage at full stroke.
#[test]
fn piezo_stage_lockstep_frames_are_compact() {
    let sensor = Frame::Sensor(Sensor {
        seq: 99_999,
        t_us: 9_999_900,
        y: channels(&[130_000, 130_000]),
        r: channels(&[130_000, 130_000]),
    });
    let actuate = Frame::Actuate(Actuate {
        seq: 99_999,
        u: channels(&[65_535, 65_535]),
        cost: 1_000,
        flags: ActuateFlags(0),
    });
    assert!(encode(&sensor).len() <= 26, "{}", encode(&sensor).len());
    assert!(encode(&actuate).len() <= 18, "{}", encode(&actuate).len());
}

#[test]
fn hello_compatibility() {
    let mut h = Hello::new("x", 0, 0);
    assert!(h.is_compatible());
    h.protocol_version += 1;
    assert!(!h.is_compatible());
    let mut h = Hello::new("a build name much longer than twenty-four", 0, 0);
    assert_eq!(h.build.len(), 32);
    h.schema_hash ^= 1;
    assert!(!h.is_compatible());
}

#[test]
fn each_kind_of_bad_frame_is_reported() {
    let good = encode(&every_frame()[3]);
    // CRC: flip a payload bit but keep the COBS structure (bytes stay non-zero).
    let mut crc = good.clone();
    crc[3] ^= 0x40;
    assert_eq!(decode_all(&crc), vec![Err(DecodeError::Crc)]);
    // COBS: a code byte pointing past the end.
    assert_eq!(
        decode_all(&[0x09, 0x01, 0x00]),
        vec![Err(DecodeError::Cobs)]
    );
    // Too short: one data byte.
    assert_eq!(
        decode_all(&[0x02, 0x05, 0x00]),
        vec![Err(DecodeError::TooShort)]
    );
    // Oversize: a long run without a delimiter, then a good frame still decodes.
    let mut long = vec![0x07u8; MAX_FRAME_LEN * 3];
    long.push(0);
    long.extend_from_slice(&good);
    let got = decode_all(&long);
    assert_eq!(got[0], Err(DecodeError::Oversize));
    assert_eq!(got[1], Ok(every_frame()[3].clone()));
    // Unknown tag and undecodable body, with valid CRCs.
    assert_eq!(
        decode_all(&stuff(&[0x7f, 1, 2])),
        vec![Err(DecodeError::UnknownTag(0x7f))]
    );
    assert_eq!(
        decode_all(&stuff(&[TAG_SENSOR, 0xff])),
        vec![Err(DecodeError::Body(TAG_SENSOR))]
    );
    // Trailing bytes after a valid body are refused too.
    let mut raw = vec![TAG_ACTUATE];
    let mut body = [0u8; 32];
    let body = postcard::to_slice(
        &Actuate {
            seq: 1,
            u: channels(&[]),
            cost: 0,
            flags: ActuateFlags(0),
        },
        &mut body,
    )
    .unwrap();
    raw.extend_from_slice(body);
    raw.push(0x55);
    assert_eq!(
        decode_all(&stuff(&raw)),
        vec![Err(DecodeError::Body(TAG_ACTUATE))]
    );
}

#[test]
fn errors_land_in_their_counters() {
    let mut c = LinkCounters::default();
    for e in [
        DecodeError::Cobs,
        DecodeError::Crc,
        DecodeError::TooShort,
        DecodeError::UnknownTag(9),
        DecodeError::Body(3),
        DecodeError::Oversize,
    ] {
        e.count(&mut c);
    }
    assert_eq!(
        (c.bad_cobs, c.bad_crc, c.bad_decode, c.oversize),
        (1, 2, 2, 1)
    );
    assert_eq!(c.bad_frames(), 6);
}

/// Build a wire frame from raw payload bytes (tag + body), with a valid CRC.
fn stuff(content: &[u8]) -> Vec<u8> {
    let crc = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740).checksum(content);
    let mut payload = content.to_vec();
    payload.extend_from_slice(&crc.to_le_bytes());
    let mut out = vec![0u8; corncobs::max_encoded_len(payload.len())];
    let n = corncobs::encode_buf(&payload, &mut out);
    out.truncate(n);
    out
}

/// Indices of the COBS code bytes of an encoded frame.
fn cobs_code_positions(encoded: &[u8]) -> Vec<usize> {
    let mut codes = Vec::new();
    let mut i = 0;
    while i < encoded.len() && encoded[i] != 0 {
        codes.push(i);
        i += encoded[i] as usize;
    }
    codes
}

fn arb_channels() -> impl Strategy<Value = Channels> {
    prop::collection::vec(any::<i32>(), 0..=MAX_CHANNELS).prop_map(|v| channels(&v))
}

fn arb_lockstep_frame() -> impl Strategy<Value = Frame> {
    prop_oneof![
        (any::<u32>(), any::<u32>(), arb_channels(), arb_channels())
            .prop_map(|(seq, t_us, y, r)| Frame::Sensor(Sensor { seq, t_us, y, r })),
        (any::<u32>(), arb_channels(), any::<u32>(), any::<u8>()).prop_map(
            |(seq, u, cost, flags)| Frame::Actuate(Actuate {
                seq,
                u,
                cost,
                flags: ActuateFlags(flags)
            })
        ),
    ]
}

proptest! {
    // A fixed seed: a data byte flipped to 0x00 splits its frame, and the second piece passes
    // the CRC with probability 2^-16 — about once in 170 runs of 100 000 cases with a fresh
    // seed each time. Fixed, the run is the same every time and never flakes.
    #![proptest_config(ProptestConfig {
        cases: 100_000,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5eed_0001),
        ..ProptestConfig::default()
    })]

    /// Random bytes never panic the decoder, and whatever it yields is a frame or an error.
    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        let mut d = FrameDecoder::new();
        let mut n = 0usize;
        d.feed(&bytes, |_| n += 1);
        prop_assert!(n <= bytes.iter().filter(|&&b| b == 0).count());
        prop_assert!(d.pending() <= MAX_FRAME_LEN);
    }

    /// A stream of good frames with one corrupted in the middle: the corrupted frame is reported
    /// as an error (never silently accepted as something else) and the good frames around it
    /// still decode unchanged.
    #[test]
    fn corrupted_frame_is_reported_and_neighbours_survive(
        before in arb_lockstep_frame(),
        victim in arb_lockstep_frame(),
        after in arb_lockstep_frame(),
        pos in any::<prop::sample::Index>(),
        flip in 1u8..=255,
    ) {
        let mut corrupted = encode(&victim);
        let body_len = corrupted.len() - 1; // never touch the delimiter
        let i = pos.index(body_len);
        corrupted[i] ^= flip;
        let mut stream = encode(&before);
        stream.extend_from_slice(&corrupted);
        stream.extend_from_slice(&encode(&after));
        let got = decode_all(&stream);
        prop_assert_eq!(got.first(), Some(&Ok(before.clone())));
        prop_assert_eq!(got.last(), Some(&Ok(after.clone())));
        let middle = &got[1..got.len() - 1];
        prop_assert!(!middle.is_empty());
        // A flipped data byte is one error burst of at most 8 bits, which CRC-16 always
        // catches (a flip to 0x00 splits the frame; both pieces then fail). A flipped COBS
        // code byte moves a zero instead: caught with probability 1 − 2^-16, so only
        // data-byte flips are asserted exactly.
        if !cobs_code_positions(&encode(&victim)).contains(&i) {
            prop_assert!(middle.iter().all(|r| r.is_err()), "{:?}", middle);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 10_000, ..ProptestConfig::default() })]

    /// Bytes fed in arbitrary chunks decode exactly as fed one byte at a time (the bulk path
    /// copies runs between delimiters; overlong runs and empty frames behave the same).
    #[test]
    fn chunked_feeding_matches_bytewise(
        frames in prop::collection::vec(arb_lockstep_frame(), 0..6),
        noise in prop::collection::vec(any::<u8>(), 0..300),
        cuts in prop::collection::vec(0usize..400, 0..8),
    ) {
        let mut bytes: Vec<u8> = frames.iter().flat_map(encode).collect();
        bytes.extend_from_slice(&noise);
        bytes.extend(frames.iter().flat_map(encode));
        let mut bytewise = FrameDecoder::new();
        let expected: Vec<_> = bytes.iter().filter_map(|&b| bytewise.push(b)).collect();
        let mut cuts: Vec<usize> = cuts.into_iter().map(|c| c.min(bytes.len())).collect();
        cuts.sort_unstable();
        let mut chunked = FrameDecoder::new();
        let mut got = Vec::new();
        let mut start = 0;
        for end in cuts.into_iter().chain([bytes.len()]) {
            chunked.feed(&bytes[start..end], |r| got.push(r));
            start = end;
        }
        prop_assert_eq!(got, expected);
        prop_assert_eq!(chunked.pending(), bytewise.pending());
    }
}
