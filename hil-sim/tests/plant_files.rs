//! The plant files shipped in `hil-sim/plants/`: each loads, the seed ones are exactly the
//! seed plants, and the effect variants build with their effects on.

use plantlab_hil::effects::EffectKind;
use plantlab_hil::plant::{PlantSpec, KNOWN_PLANTS};

fn load(name: &str) -> PlantSpec {
    let path = format!("{}/plants/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap();
    PlantSpec::from_toml(&text, &path).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn every_seed_plant_file_is_the_seed_plant() {
    for name in KNOWN_PLANTS {
        let file = load(name);
        let seed = PlantSpec::by_name(name).unwrap();
        // The files write DAC steps and LSBs to 17 digits: compare the built plants' ranges.
        assert_eq!(file.name(), seed.name());
        let (a, b) = (file.build().unwrap(), seed.build().unwrap());
        assert_eq!(a.input_limits(), b.input_limits(), "{name}");
        assert!((a.dac_lsb() / b.dac_lsb() - 1.0).abs() < 1e-12, "{name}");
        assert_eq!(a.sensor(0), b.sensor(0), "{name}");
        assert!(file.effects().is_empty(), "{name}");
    }
}

#[test]
fn effect_variants_carry_their_effects() {
    let stage = load("piezo_stage_creep");
    assert_eq!(
        stage.effects().kinds(),
        vec![EffectKind::Creep, EffectKind::ParameterMismatch]
    );
    stage.build().unwrap();
    let arm = load("arm_worn");
    assert_eq!(
        arm.effects().kinds(),
        vec![EffectKind::Backlash, EffectKind::ParameterMismatch]
    );
    arm.build().unwrap();
    let ship = load("ship_waves");
    assert_eq!(ship.effects().kinds(), vec![EffectKind::Backlash]);
    ship.build().unwrap();
}
