//! What the firmware's fixed-point laws (the piezo stage and the Prandtl–Ishlinskii
//! feedforward) can hold, in SI units: the one statement of these limits, checked by the
//! parameters' `validate` on the host before anything is sent and by the firmware on receipt.
//! The firmware's formats are asserted against them at compile time (`plantlab_firmware::fixed`,
//! `pi`, `bouc_wen`), so a configuration these limits accept always builds there.

/// Largest |drive limit| of a fixed-point law, in V: its drives are Q15.16 volts saturated to
/// 27 bits (±1024 V).
pub const MAX_FIXED_POINT_DRIVE_V: f32 = 1023.0;

/// Smallest drive span `u_max − u_min` of a fixed-point law, in V: two Q15.16 steps, so that
/// the limits stay ordered once rounded to the format.
pub const MIN_FIXED_POINT_SPAN_V: f32 = 1.0 / 32_768.0;

/// Largest drive span `u_max − u_min` of a fixed-point PI, in V: its integral is Q9.22 volts
/// (±512 V), bounded by the span.
pub const MAX_PI_SPAN_V: f32 = 511.0;

/// Largest drive span `u_max − u_min` of the Bouc–Wen inverse feedforward, in V: one step of
/// the drive is integrated in at most 600 Euler sub-steps of 0.5 V.
pub const MAX_BOUC_WEN_SPAN_V: f32 = 300.0;

/// Smallest DAC count of a fixed-point law, in V (exclusive): Q15.16 volts become counts
/// through a factor below 2 (2⁻¹⁷ V = 7.6 µV).
pub const MIN_FIXED_POINT_DAC_LSB_V: f32 = 1.0 / 131_072.0;

/// Largest proportional gain of a fixed-point PI per sensor count, `kp·sensor_lsb`, in V per
/// count (exclusive): 2¹⁴ V, a coefficient below 2³⁰ in Q15.16 volts.
pub const MAX_PI_KP_V_PER_COUNT: f64 = 16_384.0;

/// Largest integral increment of a fixed-point PI per sensor count and period,
/// `ki·dt·sensor_lsb`, in V (exclusive): 256 V, a coefficient below 2³⁰ in Q9.22 volts.
pub const MAX_PI_KI_DT_V_PER_COUNT: f64 = 256.0;

/// Largest Bouc–Wen `α` (exclusive), dimensionless: a Q1.30 mantissa.
pub const MAX_BOUC_WEN_ALPHA: f32 = 2.0;

/// Largest Bouc–Wen restoring coefficient `β + |γ|`, in 1/V (exclusive): Q0.32 per volt.
pub const MAX_BOUC_WEN_RESTORING_PER_V: f64 = 0.5;

/// Largest bound `α/(β − |γ|)` of the Bouc–Wen hysteretic voltage, in V (exclusive): it is held
/// in Q8.23 volts (±256 V).
pub const MAX_BOUC_WEN_H_V: f32 = 255.0;

/// Largest sensor count of the Bouc–Wen inverse in volts, `sensor_lsb / gain`, in V per count
/// (exclusive): 2¹⁴ V, a coefficient below 2³⁰ in Q15.16 volts.
pub const MAX_BOUC_WEN_V_PER_COUNT: f64 = 16_384.0;

/// Largest |weight| of the Prandtl–Ishlinskii inverse per sensor count, `w'·sensor_lsb`, in V per
/// count (exclusive): 2¹⁰ V, a 26-bit mantissa onto Q15.16 volts.
pub const MAX_PLAY_INVERSE_V_PER_COUNT: f32 = 1_024.0;

/// Largest threshold of the Prandtl–Ishlinskii inverse, in sensor counts (exclusive): an `i32`
/// count with room for the operator's saturating sums.
pub const MAX_PLAY_INVERSE_THRESHOLD_COUNTS: f32 = 2.0e9;

/// Largest |drive limit| of any law in DAC counts (exclusive): an Actuate channel is an `i32`.
pub const MAX_DRIVE_COUNTS: f32 = 2.0e9;
