//! What one redraw costs: the whole screen from a fixed state at both layouts, and
//! the half-block camera panel alone (the heaviest). The console redraws at most 30
//! times a second, so a draw well under 33 ms leaves the processing thread its core.
//!
//! `cargo bench --bench ui`

#[path = "../support/ui.rs"]
mod ui_support;

use kneebench::ui;
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;

fn main() {
    divan::main();
}

#[divan::bench(args = [(80, 24), (160, 48), (240, 70)])]
fn whole_screen(bencher: divan::Bencher, (w, h): (u16, u16)) {
    let app = ui_support::fixed_app();
    let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
    bencher.bench_local(|| {
        t.draw(|f| ui::draw(f, &app)).unwrap();
    });
}

#[divan::bench]
fn camera_panel_53x31(bencher: divan::Bencher) {
    let app = ui_support::fixed_app();
    let area = Rect::new(0, 0, 53, 31);
    let mut buf = Buffer::empty(area);
    bencher.bench_local(|| {
        ui::camera::render(&app, area, &mut buf);
        divan::black_box(&buf);
    });
}
