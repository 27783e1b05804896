//! `s2sim compare`: paired by token over rows valid in both runs, split filtering, seeded bootstrap, errors.

use std::process::Command;

fn s2sim(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_s2sim")).args(args).output().expect("run s2sim")
}

const HEADER: &str = "token,candidate,valid,no_at_fault_collisions,drivable_area_compliance,driving_direction_compliance,ego_progress,time_to_collision,comfort,score,error\n";

#[test]
fn paired_comparison_of_two_runs() {
    let dir = std::env::temp_dir().join(format!("s2sim-compare-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let base = dir.join("base.csv");
    let new = dir.join("new.csv");
    std::fs::write(
        &base,
        format!(
            "{HEADER}a,cv,true,1,1,1,0.5,1,1,0.5,\nb,cv,true,1,1,1,0.8,1,1,0.8,\nc,cv,true,0,1,1,0.9,1,1,0,\nd,cv,false,,,,,,,,\"bad, really\nbad\"\naverage,,3/4,0.66,1,1,0.73,1,1,0.43,\n"
        ),
    )
    .unwrap();
    std::fs::write(&new, format!("{HEADER}a,m,true,1,1,1,0.7,1,1,0.7,\nb,m,true,1,1,1,0.8,1,1,0.8,\nc,m,true,1,1,1,0.9,1,1,0.9,\nd,m,true,1,1,1,1,1,1,1,\n")).unwrap();
    let (b, n) = (base.to_str().unwrap(), new.to_str().unwrap());
    let out = s2sim(&["compare", b, n, "--bootstrap", "500"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(text.starts_with("3 scenes paired (valid in both); 0 valid only in base, 1 only in new."), "{text}");
    // PDMS: diffs 0.2, 0, 0.9 → mean 0.3667; better 2, worse 0, tied 1.
    let pdms = text.lines().find(|l| l.starts_with("| PDMS |")).unwrap();
    assert!(pdms.starts_with("| PDMS | 0.4333 | 0.8000 | +0.3667 |") && pdms.ends_with("| 2 | 0 | 1 |"), "{pdms}");
    let nc = text.lines().find(|l| l.starts_with("| NC |")).unwrap();
    assert!(nc.ends_with("| 1 | 0 | 2 |"), "{nc}");
    // Same seed, same output.
    assert_eq!(s2sim(&["compare", b, n, "--bootstrap", "500"]).stdout, out.stdout);

    // A split keeps one side.
    let split = dir.join("m.split.json");
    std::fs::write(&split, r#"{"schema": "s2sim-split/1", "val_tokens": ["a", "c"], "train_tokens": ["b", "d"]}"#)
        .unwrap();
    let out = s2sim(&["compare", b, n, "--split", split.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(text.starts_with("2 scenes paired (valid in both), validation side of"), "{text}");
    let out = s2sim(&["compare", b, n, "--split", split.to_str().unwrap(), "--side", "train"]);
    assert!(String::from_utf8_lossy(&out.stdout).starts_with("1 scenes paired"));

    // Errors: not a score CSV, two valid rows for one token, nothing paired.
    let out = s2sim(&["compare", split.to_str().unwrap(), n]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no column `token`"));
    let dup = dir.join("dup.csv");
    std::fs::write(&dup, format!("{HEADER}a,x,true,1,1,1,1,1,1,1,\na,y,true,1,1,1,1,1,1,1,\n")).unwrap();
    let out = s2sim(&["compare", dup.to_str().unwrap(), n]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("token `a` has more than one valid row"));
    let other = dir.join("other.csv");
    std::fs::write(&other, format!("{HEADER}z,x,true,1,1,1,1,1,1,1,\n")).unwrap();
    let out = s2sim(&["compare", other.to_str().unwrap(), n]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no scene is valid in both"));
    let _ = std::fs::remove_dir_all(&dir);
}
