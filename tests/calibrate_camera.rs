//! Camera calibration against chessboard views rendered through known cameras.

use kneebench::calibrate::corners::{GreyImage, detect};
use kneebench::calibrate::{Board, calibrate_camera};
use kneebench::camera::Camera;
use kneebench::profile::CameraModel;
use kneebench::sim::chessboard::{
    ChessboardLook, ChessboardRenderer, survey_views, test_camera, true_corners,
};

fn run(
    kb: bool,
    res: u32,
    board: &Board,
    n_views: usize,
    look: &ChessboardLook,
) -> (Camera, kneebench::calibrate::bundle::Solution, f64) {
    let cam = test_camera(kb, res);
    let poses = survey_views(&cam, board, n_views, 7);
    assert_eq!(poses.len(), n_views);
    let r = ChessboardRenderer::new(&cam, 5);
    let mut views = Vec::new();
    let mut det_err = Vec::new();
    for (k, pose) in poses.iter().enumerate() {
        let img = r.render(board, pose, look);
        let img = GreyImage {
            pixels: &img,
            width: res as usize,
            height: res as usize,
            first_row: 0,
        };
        let found = detect(&img, board, &format!("view {k}")).unwrap();
        let truth = true_corners(&cam, board, pose);
        for (f, t) in found.iter().zip(&truth) {
            // the labelling may be the board turned by 180°: compare as sets
            let d = truth
                .iter()
                .map(|t| (t.unwrap() - f).norm())
                .fold(f64::INFINITY, f64::min);
            let _ = t;
            det_err.push(d);
        }
        views.push(found);
    }
    let det_rms = (det_err.iter().map(|e| e * e).sum::<f64>() / det_err.len() as f64).sqrt();
    let model = if kb {
        CameraModel::KannalaBrandt
    } else {
        CameraModel::BrownConrady
    };
    let sol = calibrate_camera(model, res, res, board, &views).unwrap();
    (cam, sol, det_rms)
}

#[test]
fn kannala_brandt_clean() {
    let board = Board::parse("7x5", 5.0).unwrap();
    let (cam, sol, det) = run(true, 240, &board, 8, &ChessboardLook::clean());
    eprintln!(
        "true {cam:?}\nfound {:?}\nrms {} det {det} views {:?} std {:?} it {}",
        sol.camera, sol.rms_px, sol.view_rms_px, sol.std_dev, sol.iterations
    );
}

#[test]
fn brown_conrady_clean() {
    let board = Board::parse("7x5", 5.0).unwrap();
    let (cam, sol, det) = run(false, 240, &board, 8, &ChessboardLook::clean());
    eprintln!(
        "true {cam:?}\nfound {:?}\nrms {} det {det} views {:?} std {:?} it {}",
        sol.camera, sol.rms_px, sol.view_rms_px, sol.std_dev, sol.iterations
    );
}
