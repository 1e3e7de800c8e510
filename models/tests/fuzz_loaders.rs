//! The dataset readers under random and mutated files (proptest): NGSIM CSV and CommonRoad XML
//! never panic; a file they refuse gets an error naming the file.

use std::path::Path;

use cogtraj_models::data::{commonroad, ngsim};
use proptest::prelude::*;

const NGSIM: &str = "Vehicle_ID,Frame_ID,Local_X,Local_Y,v_Length,v_Width,v_Vel,v_Acc,Lane_ID\n\
1,10,6.0,100.0,15.0,6.0,40.0,0.5,2\n1,11,6.0,104.0,15.0,6.0,40.0,0.5,2\n\
2,10,18.0,150.0,14.0,6.0,38.0,0.0,3\n2,11,18.1,153.8,14.0,6.0,38.0,0.0,3\n";

fn read_back(name: &str, bytes: &[u8], load: impl Fn(&Path) -> Result<(), String>) -> Result<(), TestCaseError> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    if let Err(e) = load(&path) {
        prop_assert!(e.contains(name), "{e}");
    }
    Ok(())
}

fn ngsim_load(p: &Path) -> Result<(), String> {
    ngsim::load(p).map(|_| ()).map_err(|e| e.to_string())
}

fn commonroad_load(p: &Path) -> Result<(), String> {
    commonroad::load(p).map(|_| ()).map_err(|e| e.to_string())
}

proptest! {
    #[test]
    fn mutated_ngsim_files_never_panic(at in any::<prop::sample::Index>(), byte in any::<u8>(), cut in any::<prop::sample::Index>()) {
        let mut bytes = NGSIM.as_bytes().to_vec();
        let i = at.index(bytes.len());
        bytes[i] = byte;
        let end = cut.index(bytes.len() + 1);
        read_back("tracks.csv", &bytes[..end], ngsim_load)?;
    }

    #[test]
    fn random_csv_never_panics(text in "[0-9a-zA-Z_,.\\-\n]{0,400}") {
        read_back("tracks.csv", format!("Vehicle_ID,Frame_ID,Local_X,Local_Y,v_Length,v_Width,v_Vel,v_Acc,Lane_ID\n{text}").as_bytes(), ngsim_load)?;
    }

    #[test]
    fn random_xml_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..2000)) {
        let mut text = b"<?xml version=\"1.0\"?><commonRoad>".to_vec();
        text.extend(bytes);
        read_back("scene.xml", &text, commonroad_load)?;
    }
}
