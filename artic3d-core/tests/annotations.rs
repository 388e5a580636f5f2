//! Annotation readers: LASSIE and E-LASSIE CSVs (spec §14).

use std::collections::HashMap;

use artic3d_core::eval::{AnnotationSet, LASSIE_KEYPOINTS};

fn write(name: &str, text: &str) -> std::path::PathBuf {
    let p = artic3d_testkit::scratch_dir("ann", name).join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn lassie_and_e_lassie_csvs() {
    let sizes: HashMap<String, (u32, u32)> = [("input_7".to_string(), (200, 100))].into_iter().collect();
    let lassie = write(
        "lassie.csv",
        "id,img_url,kps\n7,http://x,\"[{\"\"x\"\": 50.0, \"\"y\"\": 25.0, \"\"keypointlabels\"\": [\"\"Left eye\"\"]}, {\"\"x\"\": 10, \"\"y\"\": 90, \"\"keypointlabels\"\": [\"\"Tail top\"\"]}]\"\n",
    );
    let a = AnnotationSet::from_lassie_csv(&lassie, false, &sizes).unwrap();
    assert_eq!(a.keypoint_names.len(), LASSIE_KEYPOINTS.len());
    let im = &a.images[0];
    assert_eq!(im.name, "input_7");
    assert_eq!(im.keypoints[0], [100.0, 25.0, 1.0]);
    assert_eq!(im.keypoints[5], [20.0, 90.0, 1.0]);
    assert_eq!(im.keypoints[1][2], 0.0);
    // No box: PCK normalises by the keypoint box.
    assert_eq!(im.box_side(), 80.0);
    let elassie = write(
        "elassie.csv",
        "id,kps\n7,\"[{'value': {'x': 50.0, 'y': 25.0, 'keypointlabels': ['Muzzle (tip of nose)']}}]\"\n",
    );
    let e = AnnotationSet::from_lassie_csv(&elassie, true, &sizes).unwrap();
    assert_eq!(e.images[0].keypoints[4], [100.0, 25.0, 1.0]);
    // Unknown labels and images without a size are errors.
    let bad =
        write("bad.csv", "id,kps\n7,\"[{\"\"x\"\": 1, \"\"y\"\": 1, \"\"keypointlabels\"\": [\"\"Horn\"\"]}]\"\n");
    assert!(
        AnnotationSet::from_lassie_csv(&bad, false, &sizes).unwrap_err().to_string().contains("unknown keypoint label")
    );
    let nosize = write("nosize.csv", "id,kps\n8,[]\n");
    assert!(AnnotationSet::from_lassie_csv(&nosize, false, &sizes).unwrap_err().to_string().contains("no image size"));
}
