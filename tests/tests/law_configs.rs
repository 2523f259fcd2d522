//! Every law's configuration with each of its 4-byte spans replaced by NaN, ±∞ or an extreme
//! value, as a Configure frame could carry it: the firmware refuses it with a named field or
//! builds a law whose every step — on extreme sensor values too — answers without panicking,
//! with the law's channel count, and with the safe output whenever it flags bad input.

use plantlab_firmware::controller::{Controller, Law};
use plantlab_host::law_cost::law_scripts;
use plantlab_shared::{Channels, ControllerConfig};

/// Sensor values to step each built law with: extremes and ordinary ones.
const INPUTS: [i32; 6] = [i32::MIN, -1, 0, 1, 123_456, i32::MAX];

#[test]
fn corrupted_configurations_are_refused_or_run_safely() {
    let specials = [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MAX,
        -f32::MAX,
        0.0,
    ];
    let (mut refused, mut built) = (0, 0);
    for script in law_scripts(1) {
        let mut buf = [0u8; 512];
        let bytes = postcard::to_slice(&script.controller, &mut buf)
            .unwrap()
            .to_vec();
        let channels = script.sensors[0].y.len();
        for offset in 0..bytes.len().saturating_sub(3) {
            for special in specials {
                let mut corrupted = bytes.clone();
                corrupted[offset..offset + 4].copy_from_slice(&special.to_le_bytes());
                let Ok(config) = postcard::from_bytes::<ControllerConfig>(&corrupted) else {
                    continue;
                };
                let mut law = match Law::from_config(&config) {
                    Ok(law) => law,
                    Err(report) => {
                        assert!(!report.field.is_empty(), "{}: unnamed refusal", script.name);
                        refused += 1;
                        continue;
                    }
                };
                built += 1;
                let mut safe = Channels::new();
                law.safe_output(&mut safe);
                let mut u = Channels::new();
                for a in INPUTS {
                    for b in INPUTS {
                        let y = vec![a; channels];
                        let r = vec![b; channels];
                        let flags = law.step(&y, &r, &mut u);
                        if matches!(config, ControllerConfig::Off) {
                            continue;
                        }
                        // The stage law answers for the axes the frame carries (1 or 2).
                        let expected = match config {
                            ControllerConfig::PiezoStage(_) if !flags.bad_input => channels,
                            _ => safe.len(),
                        };
                        assert_eq!(u.len(), expected, "{}: channel count", script.name);
                        if flags.bad_input {
                            assert_eq!(
                                u, safe,
                                "{}: bad input must give the safe output",
                                script.name
                            );
                        }
                    }
                }
            }
        }
    }
    // Both outcomes occur: the corruption reaches the parameters.
    assert!(
        refused > 100 && built > 100,
        "refused {refused}, built {built}"
    );
}
