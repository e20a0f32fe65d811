//! Painting (wasm32 only): the arm view, the margin and pressure bars, the plots. Geometry,
//! scaling and colours come from [`crate::view`], so what is drawn is what the host tests check.

use eframe::egui::{self, Align2, Color32, FontId, Pos2, Rect, Stroke};
use egui_plot::{Legend, Line, Plot, PlotPoints};
use pneumarm::protocol::Mode;

use crate::model::Console;
use crate::preview::Preview;
use crate::view::{self, ArmTransform, MarginLevel};

/// The arm's colour: a saturated orange that nothing else on the page uses, so a screenshot can
/// tell the arm from the rest (the browser test checks for it along the segments).
pub const ARM: Color32 = Color32::from_rgb(255, 140, 0);
const ARM_STALE: Color32 = Color32::from_rgb(120, 120, 120);
const STALE_BAR: Color32 = Color32::from_gray(85);
/// Label columns of the side panel's rows, px (monospace 11: about 6.6 px a character).
const MARGIN_LABEL_W: f32 = 212.0;
const PRESSURE_LABEL_W: f32 = 156.0;
const GHOST: Color32 = Color32::from_rgba_premultiplied(70, 110, 160, 160);
const PREVIEW: Color32 = Color32::from_rgb(80, 220, 230);
const GOAL: Color32 = Color32::from_rgb(230, 60, 200);
/// The reachable region's shade: a colour nothing else on the page uses, so a screenshot can tell
/// the region from the background (the browser test checks for it).
pub const REGION: Color32 = Color32::from_rgb(32, 62, 54);
const REGION_EDGE: Color32 = Color32::from_rgb(60, 120, 100);
/// Height of a shading row, px.
const REGION_ROW_PX: f32 = 2.0;
/// The arm view's background, also the colour the frame is cleared to.
pub const BACKGROUND: Color32 = Color32::from_rgb(24, 26, 30);

fn rgb(c: [u8; 3]) -> Color32 {
    Color32::from_rgb(c[0], c[1], c[2])
}

/// The badge colour of a mode.
pub fn mode_colour(mode: Option<Mode>) -> Color32 {
    match mode {
        None => Color32::GRAY,
        Some(Mode::Idle) => Color32::LIGHT_GRAY,
        Some(Mode::Holding) => Color32::from_rgb(110, 200, 120),
        Some(Mode::Moving | Mode::Teleop) => Color32::from_rgb(120, 180, 250),
        Some(Mode::Stopped) => Color32::from_rgb(240, 190, 60),
        Some(Mode::Estop | Mode::Fault) => Color32::from_rgb(250, 80, 80),
    }
}

/// What a frame of the arm view drew.
pub struct Drawn {
    /// The transform used, once the arm is known.
    pub transform: Option<ArmTransform>,
    /// The measured arm's joints on screen, base first (empty if no arm was drawn).
    pub joints_px: Vec<[f32; 2]>,
    /// True if the measured arm was drawn.
    pub arm: bool,
}

fn pos(p: [f32; 2]) -> Pos2 {
    Pos2::new(p[0], p[1])
}

fn polyline(painter: &egui::Painter, t: &ArmTransform, pts: &[[f64; 2]], stroke: Stroke) {
    for w in pts.windows(2) {
        painter.line_segment([pos(t.to_screen(w[0])), pos(t.to_screen(w[1]))], stroke);
    }
}

fn cross(painter: &egui::Painter, c: Pos2, r: f32, stroke: Stroke) {
    painter.line_segment([c - egui::vec2(r, r), c + egui::vec2(r, r)], stroke);
    painter.line_segment([c - egui::vec2(r, -r), c + egui::vec2(r, -r)], stroke);
}

/// Shades the reachable region and outlines its boundary.
fn region(painter: &egui::Painter, t: &ArmTransform, rings: &[Vec<[f64; 2]>]) {
    for row in crate::region::shade(rings, t, REGION_ROW_PX) {
        for [x0, x1] in row.spans_px {
            painter.rect_filled(
                Rect::from_min_max(Pos2::new(x0, row.y_px), Pos2::new(x1, row.y_px + row.h_px)),
                0.0,
                REGION,
            );
        }
    }
    let edge = Stroke::new(1.0, REGION_EDGE);
    for ring in rings {
        if let (Some(first), Some(last)) = (ring.first(), ring.last()) {
            polyline(painter, t, ring, edge);
            polyline(painter, t, &[*last, *first], edge);
        }
    }
}

/// Draws the arm view into `rect`.
///
/// One piece: the view's layers painted back to front (floor and scale bar, workspace, reference
/// ghost, preview, arm, goal, the stale mark) under one transform; the order of the code is the
/// order of the picture, and each layer is a few lines.
pub fn arm_view(painter: &egui::Painter, rect: Rect, console: &Console, now_s: f64) -> Drawn {
    // No fill of its own: the frame is cleared to [`BACKGROUND`] (one full-screen pass less for
    // a software renderer).
    let Some(arm) = &console.arm else {
        painter.text(
            rect.center(),
            Align2::CENTER_CENTER,
            "waiting for the server…",
            FontId::proportional(18.0),
            Color32::GRAY,
        );
        return Drawn {
            transform: None,
            joints_px: Vec::new(),
            arm: false,
        };
    };
    let chain = &arm.chain;
    let reach_m = chain.reach_m();
    let t = ArmTransform::fit(
        view::workspace_box(reach_m, chain.base_rad()),
        [rect.min.x + 10.0, rect.min.y + 10.0],
        [rect.width() - 20.0, rect.height() - 20.0],
    );
    let base = pos(t.to_screen([0.0, 0.0]));
    let faint = Stroke::new(1.0, Color32::from_gray(60));
    painter.circle_stroke(base, t.len_px(reach_m), faint);
    // Floor line through the base, and a scale bar of 0.1 m.
    painter.line_segment(
        [
            pos(t.to_screen([-reach_m, 0.0])),
            pos(t.to_screen([reach_m, 0.0])),
        ],
        faint,
    );
    let bar0 = Pos2::new(rect.min.x + 20.0, rect.max.y - 20.0);
    let bar1 = bar0 + egui::vec2(t.len_px(0.1), 0.0);
    painter.line_segment([bar0, bar1], Stroke::new(2.0, Color32::from_gray(160)));
    painter.text(
        bar1 + egui::vec2(6.0, 0.0),
        Align2::LEFT_CENTER,
        "100 mm",
        FontId::proportional(12.0),
        Color32::from_gray(160),
    );

    if let Some(w) = &console.workspace {
        region(painter, &t, &w.region.polygons);
    }

    let stale = console.link.is_stale(now_s);
    let seg_w = t.len_px(0.012).clamp(3.0, 14.0);

    if let Some(ghost) = console.ref_points_m() {
        polyline(painter, &t, &ghost, Stroke::new(seg_w * 0.6, GHOST));
    }
    match &console.preview {
        Some(Preview::Reachable { target_m, .. }) => {
            if let Some(p) = console.preview_points_m() {
                polyline(painter, &t, &p, Stroke::new(1.5, PREVIEW));
                for j in &p {
                    painter.circle_stroke(pos(t.to_screen(*j)), 3.0, Stroke::new(1.0, PREVIEW));
                }
            }
            painter.circle_stroke(pos(t.to_screen(*target_m)), 6.0, Stroke::new(1.5, PREVIEW));
        }
        Some(Preview::Unreachable {
            target_m,
            message,
            closest_m,
        }) => {
            let c = pos(t.to_screen(*target_m));
            cross(
                painter,
                c,
                6.0,
                Stroke::new(2.0, Color32::from_rgb(230, 70, 70)),
            );
            // Where a click goes instead: the closest reachable point, in the preview colour.
            if let Some(cl) = closest_m {
                let cp = pos(t.to_screen(*cl));
                painter.line_segment([c, cp], Stroke::new(1.0, Color32::from_rgb(130, 60, 60)));
                painter.circle_stroke(cp, 6.0, Stroke::new(1.5, PREVIEW));
            }
            painter.text(
                c + egui::vec2(10.0, -10.0),
                Align2::LEFT_BOTTOM,
                message,
                FontId::proportional(13.0),
                Color32::from_rgb(230, 120, 120),
            );
        }
        None => {}
    }

    let mut joints_px = Vec::new();
    let mut drawn = false;
    if let Some(pts) = console.arm_points_m() {
        let colour = if stale { ARM_STALE } else { ARM };
        polyline(painter, &t, &pts, Stroke::new(seg_w, colour));
        let margins = console.margins();
        for (i, j) in pts.iter().enumerate() {
            let c = pos(t.to_screen(*j));
            joints_px.push([c.x, c.y]);
            if i == 0 {
                // The base: a block the first joint sits on.
                let half = seg_w * 1.6;
                painter.rect_filled(
                    Rect::from_min_max(
                        c + egui::vec2(-half * 1.5, 0.0),
                        c + egui::vec2(half * 1.5, half * 1.5),
                    ),
                    2.0,
                    Color32::from_gray(150),
                );
            }
            if i < pts.len() - 1 {
                let level = margins
                    .get(i)
                    .map_or(MarginLevel::Ok, |m| MarginLevel::of(*m));
                let fill = if stale {
                    Color32::from_gray(90)
                } else {
                    rgb(level.rgb())
                };
                painter.circle_filled(c, seg_w * 0.9, fill);
                painter.circle_stroke(c, seg_w * 0.9, Stroke::new(1.0, Color32::BLACK));
            } else {
                // The tool point.
                painter.circle_stroke(c, seg_w * 0.8, Stroke::new(2.0, Color32::WHITE));
            }
        }
        drawn = true;
    }
    if let Some(goal) = console.state.as_ref().and_then(|s| s.goal_m) {
        let g = pos(t.to_screen(goal));
        painter.circle_stroke(g, 8.0, Stroke::new(2.0, GOAL));
        cross(painter, g, 4.0, Stroke::new(2.0, GOAL));
    }
    if stale && drawn {
        painter.text(
            // Top left, under the banner: the middle is where the arm stands and reaches.
            rect.left_top() + egui::vec2(12.0, 40.0),
            Align2::LEFT_TOP,
            "STALE DATA",
            FontId::proportional(28.0),
            Color32::from_rgb(230, 120, 60),
        );
    }
    painter.text(
        rect.right_bottom() + egui::vec2(-10.0, -10.0),
        Align2::RIGHT_BOTTOM,
        "shaded: reachable · click: go to (closest reachable point) · drag: teleop · Esc: e-stop",
        FontId::proportional(12.0),
        Color32::from_gray(140),
    );
    Drawn {
        transform: Some(t),
        joints_px,
        arm: drawn,
    }
}

/// One row: `text` in a label column `label_w` wide, then a bar filled from `frac_lo` to
/// `frac_hi` (0..=1) in `colour`, with an optional white tick. The text is beside the bar, not on
/// it, so that it stays readable whatever the fill.
fn bar(
    ui: &mut egui::Ui,
    label_w: f32,
    frac_lo: f32,
    frac_hi: f32,
    colour: Color32,
    tick: Option<f32>,
    text: &str,
) {
    let (row, _) =
        ui.allocate_exact_size(egui::vec2(ui.available_width(), 16.0), egui::Sense::hover());
    let p = ui.painter();
    p.text(
        row.left_center(),
        Align2::LEFT_CENTER,
        text,
        FontId::monospace(11.0),
        Color32::from_gray(220),
    );
    let rect = Rect::from_min_max(Pos2::new(row.min.x + label_w, row.min.y), row.max);
    p.rect_filled(rect, 2.0, Color32::from_gray(45));
    let x = |f: f32| rect.min.x + f.clamp(0.0, 1.0) * rect.width();
    let (a, b) = (x(frac_lo.min(frac_hi)), x(frac_lo.max(frac_hi)));
    p.rect_filled(
        Rect::from_min_max(
            Pos2::new(a, rect.min.y),
            Pos2::new(b.max(a + 1.0), rect.max.y),
        ),
        2.0,
        colour,
    );
    if let Some(f) = tick {
        let tx = x(f);
        p.line_segment(
            [
                Pos2::new(tx, rect.min.y - 2.0),
                Pos2::new(tx, rect.max.y + 2.0),
            ],
            Stroke::new(2.0, Color32::WHITE),
        );
    }
}

/// A replay's time bar in `rect`: the track, the part played (`at`, 0..1) and a knob there.
pub fn time_bar(painter: &egui::Painter, rect: Rect, at: f32) {
    let track = Rect::from_min_max(
        egui::pos2(rect.min.x, rect.center().y - 3.0),
        egui::pos2(rect.max.x, rect.center().y + 3.0),
    );
    painter.rect_filled(track, 3.0, Color32::from_gray(70));
    let x = rect.min.x + rect.width() * at.clamp(0.0, 1.0);
    let played = Rect::from_min_max(track.min, egui::pos2(x, track.max.y));
    painter.rect_filled(played, 3.0, Color32::from_rgb(110, 170, 240));
    painter.circle_filled(egui::pos2(x, rect.center().y), 7.0, Color32::WHITE);
}

/// Margins, pressures and events; `stale` greys the bars (they show the last state known).
pub fn side_panel(ui: &mut egui::Ui, console: &Console, stale: bool) {
    let Some(s) = &console.state else {
        ui.label("no state yet");
        return;
    };
    let live = |c: Color32| if stale { STALE_BAR } else { c };
    ui.heading(if stale {
        "joint margins (stale)"
    } else {
        "joint margins"
    });
    ui.label(hint(
        "bar: angle from 0 within [lower, upper] limit; red below 10 %",
    ));
    let margins = console.margins();
    for (i, (q, lim)) in s.q_rad.iter().zip(&s.q_limit_rad).enumerate() {
        let m = margins.get(i).copied().unwrap_or(0.0);
        let level = MarginLevel::of(m);
        let span = (lim[1] - lim[0]).max(1e-9);
        let zero = ((0.0 - lim[0]) / span) as f32;
        let at = ((q - lim[0]) / span) as f32;
        bar(
            ui,
            MARGIN_LABEL_W,
            zero,
            at,
            live(rgb(level.rgb())),
            Some(zero),
            &format!(
                "J{} {:+6.1}° [{:+5.1}, {:+5.1}] {:3.0} %",
                i + 1,
                q.to_degrees(),
                lim[0].to_degrees(),
                lim[1].to_degrees(),
                m * 100.0
            ),
        );
    }
    ui.add_space(8.0);
    ui.heading(if stale {
        "pressures (stale)"
    } else {
        "pressures"
    });
    ui.label(hint("bar: measured; white tick: reference (kPa)"));
    let full = view::bar_full_pa(console.history.max_pressure_pa());
    for (i, (p, r)) in s.pressure_pa.iter().zip(&s.pressure_ref_pa).enumerate() {
        for k in 0..2 {
            bar(
                ui,
                PRESSURE_LABEL_W,
                0.0,
                view::bar_fraction(p[k], full),
                live(Color32::from_rgb(60, 120, 200)),
                Some(view::bar_fraction(r[k], full)),
                &format!(
                    "J{} m{} {:4.0} / {:4.0} kPa",
                    i + 1,
                    k + 1,
                    p[k] / 1e3,
                    r[k] / 1e3
                ),
            );
        }
    }
    ui.add_space(8.0);
    ui.heading("events");
    for e in console.events.iter().rev() {
        ui.label(e);
    }
    if let Some(a) = &console.arm {
        ui.add_space(8.0);
        ui.label(format!("server {} · {} joints", a.version, a.chain.n()));
    }
}

fn hint(text: &str) -> egui::RichText {
    egui::RichText::new(text)
        .small()
        .color(Color32::from_gray(150))
}

/// Time plots of the joint angles and pressures (on the console's background: a fill of their
/// own would cost a software renderer a pass over a fifth of the screen).
pub fn plots(ui: &mut egui::Ui, console: &Console) {
    let h = console.history.window_s();
    let n = console.state.as_ref().map_or(0, |s| s.q_rad.len());
    let height = (ui.available_height() - 8.0).max(80.0);
    ui.columns(2, |cols| {
        Plot::new("angles")
            .height(height)
            .legend(Legend::default())
            .allow_drag(false)
            .allow_zoom(false)
            .allow_scroll(false)
            .show_background(false)
            .include_x(-h)
            .include_x(0.0)
            .include_y(-35.0)
            .include_y(35.0)
            .x_axis_label("s")
            .y_axis_label("angle °")
            .show(&mut cols[0], |p| {
                for j in 0..n {
                    let pts = console
                        .history
                        .series(|s| s.q_rad.get(j).map(|q| q.to_degrees()));
                    p.line(Line::new(format!("q{}", j + 1), PlotPoints::from(pts)));
                }
            });
        // Twelve pressures make a legend taller than the plot: they are told apart in the bars.
        Plot::new("pressures")
            .height(height)
            .allow_drag(false)
            .allow_zoom(false)
            .allow_scroll(false)
            .show_background(false)
            .include_x(-h)
            .include_x(0.0)
            .include_y(0.0)
            .include_y(600.0)
            .x_axis_label("s")
            .y_axis_label("pressure kPa")
            .show(&mut cols[1], |p| {
                for j in 0..n {
                    for k in 0..2 {
                        let pts = console
                            .history
                            .series(|s| s.pressure_pa.get(j).map(|pr| pr[k] / 1e3));
                        p.line(Line::new(
                            format!("p{}.{}", j + 1, k + 1),
                            PlotPoints::from(pts),
                        ));
                    }
                }
            });
    });
}
