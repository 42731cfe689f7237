//! Chessboard inner corners with sub-pixel refinement.
//!
//! 1. Saddle points: on the image smoothed with σ = 1 px, an X-junction of two dark and
//!    two bright squares is a saddle of the intensity, where the Hessian's determinant
//!    is negative; local maxima of `−det H` are candidates.
//! 2. A candidate must look like an X-junction on a ring around it: intensity crosses its
//!    mean four times, and opposite points agree (the board's own outline makes L- and
//!    T-junctions, which cross twice; they also make weaker saddles).
//! 3. The grid is grown from a seed whose four nearest candidates form a cross: each
//!    unassigned neighbour of the grid is predicted from its assigned neighbours (the
//!    step continued, or a parallelogram) and takes the nearest candidate within a third
//!    of the local step. This follows the board's squares as they shrink and bend
//!    towards the fisheye's edge, where a global homography would not.
//! 4. Each identified corner is refined as OpenCV's `cornerSubPix` does: the point `q`
//!    where every image gradient `g(p)` in a window is orthogonal to `p − q`,
//!    `q = (Σ w g gᵀ)⁻¹ Σ w g gᵀ p`, iterated, with a Gaussian window sized to that
//!    corner's own squares (small where the lens compresses them, so the window never
//!    reaches the next corner, and where curved edges would bias it least).

use std::collections::HashMap;

use nalgebra::{Matrix2, Vector2};

use super::{Board, Error, Result};
use crate::vision::GrayImage;

/// Finds the board's inner corners, in board order (row-major, `j·cols + i`).
///
/// `view` names the image in the error. The labelling is one of the board's symmetries
/// (a rectangular board looks the same turned by 180°), which only changes the view's
/// pose, never the intrinsics.
pub fn detect(image: &GrayImage, board: &Board, view: &str) -> Result<Vec<Vector2<f64>>> {
    let (w, top) = (image.width, image.origin_row);
    let h = image.height + top;
    if image.data.len() != w * image.height || w < 16 || image.height < 16 {
        return Err(Error::NoBoard {
            view: view.to_owned(),
            cols: board.cols,
            rows: board.rows,
            found: 0,
        });
    }
    // the full frame in 8-bit units (the thresholds below are in them), the rows
    // above the image (a FRAME's force rows) black: corners come out in the
    // camera's full-frame pixels
    let mut raw = vec![0f32; w * h];
    for (r, &v) in raw[top * w..].iter_mut().zip(&image.data) {
        *r = (v * 255.0).round();
    }
    let smooth = blur(&raw, w, h, 1.0);
    let candidates = saddle_candidates(&smooth, w, h, top);
    // a coarse sub-pixel step so that the grid growth predicts well
    // gradients of the smoothed image: measured more accurate than the raw one's on
    // antialiased renders (corner RMS 0.047 → 0.039 px, 240², Kannala-Brandt)
    let grad = gradients(&smooth, w, h);
    let mut pts: Vec<Vector2<f64>> = candidates
        .iter()
        .filter_map(|&(x, y)| refine(&grad, w, h, Vector2::new(x as f64, y as f64), 2.0, 5.0))
        .filter(|p| is_x_junction(&smooth, w, h, *p, 2.5))
        .collect();
    dedup(&mut pts, 1.5);
    let grid = grow_grid(&pts, board).ok_or_else(|| Error::NoBoard {
        view: view.to_owned(),
        cols: board.cols,
        rows: board.rows,
        found: best_partial(&pts, board),
    })?;
    // final refinement with a window sized to each corner's squares
    let mut out = Vec::with_capacity(grid.len());
    for j in 0..board.rows {
        for i in 0..board.cols {
            let p = grid[j * board.cols + i];
            let mut spacing = f64::INFINITY;
            for (di, dj) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (a, b) = (i as i64 + di, j as i64 + dj);
                if a >= 0 && b >= 0 && (a as usize) < board.cols && (b as usize) < board.rows {
                    spacing = spacing.min((grid[b as usize * board.cols + a as usize] - p).norm());
                }
            }
            let sigma = (spacing * 0.22).clamp(1.0, 6.0);
            let q = refine(&grad, w, h, p, sigma, spacing * 0.5).ok_or_else(|| Error::NoBoard {
                view: view.to_owned(),
                cols: board.cols,
                rows: board.rows,
                found: out.len(),
            })?;
            out.push(q);
        }
    }
    Ok(out)
}

/// Separable sampled Gaussian: `vision::blur`'s kernel and convolutions (reflected
/// edges), the project's one direct Gaussian.
fn blur(img: &[f32], w: usize, h: usize, sigma: f32) -> Vec<f32> {
    let k = crate::vision::blur::gaussian_kernel(sigma);
    let mut tmp = vec![0.0; img.len()];
    let mut out = vec![0.0; img.len()];
    crate::vision::blur::convolve_rows(img, w, h, &k, &mut tmp);
    crate::vision::blur::convolve_cols(&tmp, w, h, &k, &mut out);
    out
}

/// Local maxima (5×5) of `−det H` above 2 % of the strongest.
fn saddle_candidates(s: &[f32], w: usize, h: usize, first_row: usize) -> Vec<(usize, usize)> {
    let mut resp = vec![0f32; w * h];
    let top = first_row + 2;
    let mut max = 0f32;
    for y in top..h - 2 {
        for x in 2..w - 2 {
            let c = s[y * w + x];
            let ixx = s[y * w + x + 1] + s[y * w + x - 1] - 2.0 * c;
            let iyy = s[(y + 1) * w + x] + s[(y - 1) * w + x] - 2.0 * c;
            let ixy = (s[(y + 1) * w + x + 1] + s[(y - 1) * w + x - 1]
                - s[(y + 1) * w + x - 1]
                - s[(y - 1) * w + x + 1])
                / 4.0;
            let r = ixy * ixy - ixx * iyy;
            if r > 0.0 {
                resp[y * w + x] = r;
                max = max.max(r);
            }
        }
    }
    let threshold = max * 0.02;
    let mut out = Vec::new();
    if max <= 0.0 {
        return out;
    }
    for y in top + 2..h - 4 {
        for x in 4..w - 4 {
            let r = resp[y * w + x];
            if r <= threshold {
                continue;
            }
            let mut is_max = true;
            'n: for dy in -2isize..=2 {
                for dx in -2isize..=2 {
                    if dx == 0 && dy == 0 {
                        continue;
                    }
                    let o = resp[(y as isize + dy) as usize * w + (x as isize + dx) as usize];
                    // ties broken towards the first in scan order
                    if o > r || (o >= r && (dy < 0 || (dy == 0 && dx < 0))) {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if is_max {
                out.push((x, y));
            }
        }
    }
    out
}

fn bilinear(s: &[f32], w: usize, h: usize, x: f64, y: f64) -> Option<f64> {
    if !(x >= 0.0 && y >= 0.0 && x <= (w - 1) as f64 && y <= (h - 1) as f64) {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let g = |xx: usize, yy: usize| f64::from(s[yy * w + xx]);
    Some(
        g(x0, y0) * (1.0 - fx) * (1.0 - fy)
            + g(x1, y0) * fx * (1.0 - fy)
            + g(x0, y1) * (1.0 - fx) * fy
            + g(x1, y1) * fx * fy,
    )
}

/// Sixteen points on a ring: the intensity must cross its mean four times, the two
/// bright and two dark arcs opposite each other, with a real contrast.
fn is_x_junction(s: &[f32], w: usize, h: usize, p: Vector2<f64>, radius: f64) -> bool {
    const N: usize = 16;
    let mut ring = [0f64; N];
    for (k, v) in ring.iter_mut().enumerate() {
        let a = k as f64 * std::f64::consts::TAU / N as f64;
        match bilinear(s, w, h, p.x + radius * a.cos(), p.y + radius * a.sin()) {
            Some(g) => *v = g,
            None => return false,
        }
    }
    let (lo, hi) = ring
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if hi - lo < 20.0 {
        return false;
    }
    let mean = ring.iter().sum::<f64>() / N as f64;
    let crossings = (0..N)
        .filter(|&k| (ring[k] > mean) != (ring[(k + 1) % N] > mean))
        .count();
    // opposite points of an X-junction are alike; across an L- or T-junction they differ
    let asym = (0..N / 2)
        .map(|k| (ring[k] - ring[k + N / 2]).abs())
        .sum::<f64>()
        / (N / 2) as f64;
    crossings == 4 && asym < 0.35 * (hi - lo)
}

/// Central differences of the raw image.
fn gradients(img: &[f32], w: usize, h: usize) -> Vec<[f32; 2]> {
    let mut g = vec![[0f32; 2]; w * h];
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            g[y * w + x] = [
                (img[y * w + x + 1] - img[y * w + x - 1]) / 2.0,
                (img[(y + 1) * w + x] - img[(y - 1) * w + x]) / 2.0,
            ];
        }
    }
    g
}

/// `cornerSubPix`: iterate `q = (Σ w g gᵀ)⁻¹ Σ w g gᵀ p` with a Gaussian window of `sigma`
/// about the current `q` (truncated at 2.5 σ); `None` if it leaves the image, drifts more
/// than 2 σ or the system is singular.
fn refine(
    grad: &[[f32; 2]],
    w: usize,
    h: usize,
    start: Vector2<f64>,
    sigma: f64,
    reach: f64,
) -> Option<Vector2<f64>> {
    let half = (2.5 * sigma).min(reach).ceil().max(1.0) as i64;
    let mut q = start;
    for _ in 0..30 {
        let (cx, cy) = (q.x.round() as i64, q.y.round() as i64);
        if cx - half < 1 || cy - half < 1 || cx + half >= w as i64 - 1 || cy + half >= h as i64 - 1
        {
            return None;
        }
        let mut a = Matrix2::zeros();
        let mut b = Vector2::zeros();
        for y in cy - half..=cy + half {
            for x in cx - half..=cx + half {
                let d2 = (x as f64 - q.x).powi(2) + (y as f64 - q.y).powi(2);
                let wt = (-d2 / (2.0 * sigma * sigma)).exp();
                let [gx, gy] = grad[y as usize * w + x as usize];
                let g = Vector2::new(f64::from(gx), f64::from(gy));
                let ggt = g * g.transpose() * wt;
                a += ggt;
                b += ggt * Vector2::new(x as f64, y as f64);
            }
        }
        let next = a.try_inverse()? * b;
        let step = (next - q).norm();
        q = next;
        if (q - start).norm() > 2.0 * sigma + 1.0 || !q.x.is_finite() {
            return None;
        }
        if step < 1e-4 {
            break;
        }
    }
    Some(q)
}

fn dedup(pts: &mut Vec<Vector2<f64>>, radius: f64) {
    let mut kept: Vec<Vector2<f64>> = Vec::with_capacity(pts.len());
    for p in pts.iter() {
        if kept.iter().all(|k| (k - p).norm() > radius) {
            kept.push(*p);
        }
    }
    *pts = kept;
}

/// Four nearest neighbours of `c` that pair into two opposite directions.
fn cross_at(pts: &[Vector2<f64>], c: usize) -> Option<[usize; 4]> {
    let mut near: Vec<(f64, usize)> = pts
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != c)
        .map(|(i, p)| ((p - pts[c]).norm(), i))
        .collect();
    if near.len() < 4 {
        return None;
    }
    near.sort_by(|a, b| a.0.total_cmp(&b.0));
    let four: Vec<usize> = near[..4].iter().map(|x| x.1).collect();
    if near[3].0 > 2.0 * near[0].0 {
        return None;
    }
    let dir = |i: usize| (pts[i] - pts[c]).normalize();
    let a = four[0];
    let (opp, _) = four[1..]
        .iter()
        .map(|&i| (i, dir(i).dot(&dir(a))))
        .min_by(|x, y| x.1.total_cmp(&y.1))?;
    let rest: Vec<usize> = four[1..].iter().copied().filter(|&i| i != opp).collect();
    if dir(a).dot(&dir(opp)) > -0.8 || dir(rest[0]).dot(&dir(rest[1])) > -0.8 {
        return None;
    }
    if dir(a).dot(&dir(rest[0])).abs() > 0.7 {
        return None;
    }
    Some([a, opp, rest[0], rest[1]])
}

type Grid = HashMap<(i64, i64), usize>;

/// Grows a grid from seed `c`; the map from grid cell to candidate.
fn grow_from(pts: &[Vector2<f64>], c: usize) -> Option<Grid> {
    let [a, b, d, e] = cross_at(pts, c)?;
    let mut grid: Grid = HashMap::new();
    let mut used = vec![false; pts.len()];
    for (cell, i) in [
        ((0, 0), c),
        ((1, 0), a),
        ((-1, 0), b),
        ((0, 1), d),
        ((0, -1), e),
    ] {
        grid.insert(cell, i);
        used[i] = true;
    }
    loop {
        let mut added = false;
        let cells: Vec<(i64, i64)> = grid.keys().copied().collect();
        let mut targets: Vec<(i64, i64)> = Vec::new();
        for (i, j) in cells {
            for t in [(i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)] {
                if !grid.contains_key(&t) && !targets.contains(&t) {
                    targets.push(t);
                }
            }
        }
        targets.sort_unstable();
        for t in targets {
            if grid.contains_key(&t) {
                continue;
            }
            let Some((pred, step)) = predict(pts, &grid, t) else {
                continue;
            };
            let tol = (step * 0.33).max(1.0);
            let best = pts
                .iter()
                .enumerate()
                .filter(|&(k, _)| !used[k])
                .map(|(k, p)| ((p - pred).norm(), k))
                .filter(|&(d, _)| d < tol)
                .min_by(|x, y| x.0.total_cmp(&y.0));
            if let Some((_, k)) = best {
                grid.insert(t, k);
                used[k] = true;
                added = true;
            }
        }
        if !added || grid.len() > 10_000 {
            break;
        }
    }
    Some(grid)
}

/// Where cell `t` should be, from its assigned neighbours; with the local step length.
fn predict(pts: &[Vector2<f64>], grid: &Grid, t: (i64, i64)) -> Option<(Vector2<f64>, f64)> {
    let at = |c: (i64, i64)| grid.get(&c).map(|&k| pts[k]);
    let mut sum = Vector2::zeros();
    let mut steps = 0.0;
    let mut n = 0.0;
    for (di, dj) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
        let n1 = (t.0 - di, t.1 - dj);
        let Some(p1) = at(n1) else { continue };
        if let Some(p2) = at((t.0 - 2 * di, t.1 - 2 * dj)) {
            // the step continued, with its change of length (the lens's compression)
            let p3 = at((t.0 - 3 * di, t.1 - 3 * dj));
            let step = p1 - p2;
            let pred = match p3 {
                Some(p3) => p1 + step + (step - (p2 - p3)),
                None => p1 + step,
            };
            sum += pred;
            steps += step.norm();
            n += 1.0;
        }
        for (ei, ej) in [(dj, di), (-dj, -di)] {
            // parallelogram: t = n1 + (m − m1) with m beside t, m1 beside n1
            let (Some(m), Some(m1)) = (at((t.0 + ei, t.1 + ej)), at((n1.0 + ei, n1.1 + ej))) else {
                continue;
            };
            sum += p1 + (m - m1);
            steps += (p1 - m1).norm();
            n += 1.0;
        }
    }
    (n > 0.0).then(|| (sum / n, steps / n))
}

/// The grid's corners in board order, if the grown grid is exactly the board.
fn board_order(pts: &[Vector2<f64>], grid: &Grid, board: &Board) -> Option<Vec<Vector2<f64>>> {
    let (i0, i1) = (
        grid.keys().map(|c| c.0).min()?,
        grid.keys().map(|c| c.0).max()?,
    );
    let (j0, j1) = (
        grid.keys().map(|c| c.1).min()?,
        grid.keys().map(|c| c.1).max()?,
    );
    let (ni, nj) = ((i1 - i0 + 1) as usize, (j1 - j0 + 1) as usize);
    if grid.len() != ni * nj {
        return None;
    }
    let transpose = if (ni, nj) == (board.cols, board.rows) {
        false
    } else if (ni, nj) == (board.rows, board.cols) {
        true
    } else {
        return None;
    };
    let cell = |i: usize, j: usize| {
        let (a, b) = if transpose { (j, i) } else { (i, j) };
        pts[grid[&(i0 + a as i64, j0 + b as i64)]]
    };
    let mut out: Vec<Vector2<f64>> = (0..board.rows)
        .flat_map(|j| (0..board.cols).map(move |i| (i, j)))
        .map(|(i, j)| cell(i, j))
        .collect();
    // right-handed: seen from the front, board x then y turn like image u then v
    let di = out[1] - out[0];
    let dj = out[board.cols] - out[0];
    if di.x * dj.y - di.y * dj.x < 0.0 {
        let flipped: Vec<Vector2<f64>> = (0..board.rows)
            .flat_map(|j| (0..board.cols).map(move |i| (i, board.rows - 1 - j)))
            .map(|(i, j)| out[j * board.cols + i])
            .collect();
        out = flipped;
    }
    Some(out)
}

/// Tries seeds near the candidates' centroid first.
fn grow_grid(pts: &[Vector2<f64>], board: &Board) -> Option<Vec<Vector2<f64>>> {
    if pts.len() < board.len() {
        return None;
    }
    let centroid = pts.iter().sum::<Vector2<f64>>() / pts.len() as f64;
    let mut order: Vec<usize> = (0..pts.len()).collect();
    order.sort_by(|&a, &b| {
        (pts[a] - centroid)
            .norm()
            .total_cmp(&(pts[b] - centroid).norm())
    });
    for &c in order.iter().take(12) {
        if let Some(grid) = grow_from(pts, c)
            && let Some(out) = board_order(pts, &grid, board)
        {
            return Some(out);
        }
    }
    None
}

/// The largest grid any seed grows, for the error message.
fn best_partial(pts: &[Vector2<f64>], board: &Board) -> usize {
    (0..pts.len().min(12))
        .filter_map(|c| grow_from(pts, c))
        .map(|g| g.len())
        .max()
        .unwrap_or(0)
        .min(board.len())
}
