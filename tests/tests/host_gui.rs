//! Host test: opens the editor in an X11 window under Xvfb, as a host embeds it, while the
//! plugin processes notes, and saves a screenshot to `target/host-tests/editor.png`.
//!
//! Its own test binary, because it sets `DISPLAY` for the process. Skipped with a message where
//! Xvfb is not installed (a failure under CI), on non-Linux systems, or with
//! `PIANIST_GUI_TEST=0`; it needs no project data.

// It drives Xlib directly and sets DISPLAY for its own process: each block says why it is sound.
#![allow(unsafe_code)]

mod host_support;

#[cfg(target_os = "linux")]
#[test]
fn editor_opens_under_xvfb_and_draws_the_skeleton_where_the_pose_puts_it() {
    use std::path::Path;
    use std::process::{Command, Stdio};
    use std::time::{Duration, Instant};

    use clack_extensions::gui::{GuiApiType, GuiConfiguration, GuiSize, Window};
    use host_support::*;
    use x11_dl::xlib;

    if std::env::var_os("PIANIST_GUI_TEST").and_then(|v| v.to_str().map(|v| v == "0")) == Some(true)
    {
        eprintln!("skipping the editor test: PIANIST_GUI_TEST=0");
        return;
    }
    if Command::new("Xvfb")
        .arg("-help")
        .stderr(Stdio::null())
        .stdout(Stdio::null())
        .status()
        .is_err()
    {
        pianist_tests::skip_unless_ci(
            "the editor test: Xvfb is not installed (apt-get install xvfb)",
        );
        return;
    }
    let display_number = 50 + std::process::id() % 400;
    // Xvfb runs under a small watchdog that stops it once this process has exited: stopping it
    // earlier would make Xlib end the process when the editor's thread next touches the display.
    let watchdog = format!(
        "Xvfb :{display_number} -screen 0 1280x800x24 -nolisten tcp 2>/dev/null & x=$!; \
         while kill -0 {} 2>/dev/null; do sleep 0.5; done; kill $x",
        std::process::id()
    );
    #[allow(
        clippy::zombie_processes,
        reason = "the watchdog outlives this process on purpose (see above)"
    )]
    let _watchdog = Command::new("sh")
        .args(["-c", &watchdog])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("cannot start Xvfb");
    let socket = format!("/tmp/.X11-unix/X{display_number}");
    let start = Instant::now();
    while !Path::new(&socket).exists() {
        assert!(start.elapsed() < DEADLINE, "Xvfb did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: this binary has this one test; nothing else reads the environment meanwhile.
    unsafe { std::env::set_var("DISPLAY", format!(":{display_number}")) };

    let x = xlib::Xlib::open().expect("libX11 is not available");
    let name = std::ffi::CString::new(format!(":{display_number}")).unwrap();
    // SAFETY: plain Xlib calls on a display this test opened; pointers are checked.
    let (display, root, parent) = unsafe {
        let display = (x.XOpenDisplay)(name.as_ptr());
        assert!(!display.is_null(), "cannot open the Xvfb display");
        let screen = (x.XDefaultScreen)(display);
        let root = (x.XRootWindow)(display, screen);
        let parent = (x.XCreateSimpleWindow)(
            display,
            root,
            0,
            0,
            1000,
            680,
            0,
            0,
            (x.XBlackPixel)(display, screen),
        );
        (x.XMapWindow)(display, parent);
        (x.XFlush)(display);
        (display, root, parent)
    };

    let osc = OscListener::start();
    let mut plugin = configured_plugin(&osc, "procedural", |_| {});
    let gui = plugin.gui();
    let configuration = GuiConfiguration {
        api_type: GuiApiType::X11,
        is_floating: false,
    };
    gui.create(&plugin.instance.plugin_handle(), configuration)
        .expect("the editor is created");
    let size = gui
        .get_size(&plugin.instance.plugin_handle())
        .unwrap_or(GuiSize {
            width: 980,
            height: 640,
        });
    // SAFETY: `parent` is a live X11 window of this test.
    unsafe {
        gui.set_parent(
            &plugin.instance.plugin_handle(),
            Window::from_x11_handle(parent),
        )
    }
    .expect("the editor embeds in the host window");
    gui.show(&plugin.instance.plugin_handle())
        .expect("the editor shows");

    // Play a few chords so the skeleton, roll and counters have something to show.
    let mut processor = plugin.activate(48_000.0, 512);
    let mut events = Vec::new();
    for (i, chord) in [[48u8, 60, 64], [50, 62, 65], [43, 59, 62], [48, 60, 67]]
        .iter()
        .enumerate()
    {
        for &k in chord {
            events.push((i as u64 * 24_000 + 100, In::NoteOn(k, 0.8)));
            events.push((i as u64 * 24_000 + 20_000, In::NoteOff(k)));
        }
    }
    events.sort_by_key(|e| e.0);
    let (width, height) = (size.width.min(1000), size.height.min(680));
    // The screen as RGB rows of `width` pixels.
    let grab = || -> Vec<u8> {
        // SAFETY: the image comes from the live display and is freed after copying.
        unsafe {
            let image = (x.XGetImage)(
                display,
                root,
                0,
                0,
                width,
                height,
                (x.XAllPlanes)(),
                xlib::ZPixmap,
            );
            assert!(!image.is_null(), "cannot read the screen");
            let img = &*image;
            let mut rgb = Vec::with_capacity((img.width * img.height * 3) as usize);
            for y in 0..img.height {
                for x_ in 0..img.width {
                    let offset = (y * img.bytes_per_line + x_ * 4) as usize;
                    let p = std::slice::from_raw_parts(img.data.add(offset) as *const u8, 4);
                    rgb.extend([p[2], p[1], p[0]]);
                }
            }
            (x.XDestroyImage)(image);
            rgb
        }
    };
    let start = Instant::now();
    loop {
        processor.run(
            48_000,
            512,
            TransportPlan::Playing {
                start_s: 0.0,
                loop_s: None,
            },
            &events,
        );
        plugin.pump();
        std::thread::sleep(Duration::from_millis(300));
        let rgb = grab();
        let colors: std::collections::HashSet<&[u8]> = rgb
            .chunks_exact(3)
            .enumerate()
            .filter(|(i, _)| i % 7 == 0)
            .map(|(_, p)| p)
            .collect();
        // A drawn editor has many colors (text, skeleton, notes); a black window has one.
        if colors.len() > 20 {
            break;
        }
        assert!(start.elapsed() < DEADLINE, "the editor never drew anything");
    }

    // No more frames: the editor keeps showing the last pose, which OSC sent last.
    let frames = osc.wait_quiet();
    let last = frames.last().expect("OSC frames while playing");
    for _ in 0..4 {
        plugin.pump();
        std::thread::sleep(Duration::from_millis(200));
    }
    let png_rgb = grab();
    let at = |px: usize, py: usize| -> [u8; 3] {
        let i = 3 * (py * width as usize + px);
        [png_rgb[i], png_rgb[i + 1], png_rgb[i + 2]]
    };
    // The skeleton panel is the editor's first widget, filled with its background colour
    // (24, 26, 30): its top-left is the first such pixel, its height the run down its left side.
    const PANEL_RGB: [u8; 3] = [24, 26, 30];
    let panel = (0..height as usize)
        .flat_map(|py| (0..width as usize).map(move |px| (px, py)))
        .filter(|&(px, py)| at(px, py) == PANEL_RGB);
    let left = panel
        .clone()
        .map(|(px, _)| px)
        .min()
        .expect("no skeleton panel");
    let top = panel.map(|(_, py)| py).min().unwrap();
    let mut bottom = top + 8;
    while bottom + 1 < height as usize && at(left + 2, bottom + 1) == PANEL_RGB {
        bottom += 1;
    }
    let panel_h = (bottom + 1 - top) as f32;
    // The panel is 540 x 360 points, the 720 x 480 image plane (the procedural performer's) at
    // 3/4 scale, so a joint at unit coordinates (u, v) is drawn at top-left + (u, v) x size.
    let panel_w = panel_h * 1.5;
    let white = |p: [u8; 3]| p.iter().all(|&c| c >= 230);
    let mut missing = Vec::new();
    for j in 0..8 {
        let (u, v) = (last.coords[2 * j], last.coords[2 * j + 1]);
        assert!(
            (0.0..=1.0).contains(&u) && (0.0..=1.0).contains(&v),
            "joint {j} off the canvas"
        );
        let cx = left as f32 + u * panel_w;
        let cy = top as f32 + v * panel_h;
        // Each joint is a white dot (radius 3 px at this scale) centred on its position.
        let dot = (-1..=1).any(|dy: i32| {
            (-1..=1).any(|dx: i32| {
                white(at(
                    (cx.round() as i32 + dx) as usize,
                    (cy.round() as i32 + dy) as usize,
                ))
            })
        });
        if !dot {
            missing.push((j, cx, cy, at(cx as usize, cy as usize)));
        }
    }
    assert!(
        missing.is_empty(),
        "no white joint dot where the pose puts it (joint, x, y, pixel): {missing:?}; panel \
         at ({left}, {top}), {panel_w} x {panel_h}"
    );
    // Dots, not a white panel: white covers a small part of it.
    let white_share = (top..=bottom)
        .flat_map(|py| (left..left + panel_w as usize).map(move |px| (px, py)))
        .filter(|&(px, py)| white(at(px, py)))
        .count() as f32
        / (panel_w * panel_h);
    assert!(white_share < 0.05, "{white_share} of the panel is white");
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/host-tests/editor.png");
    let file = std::fs::File::create(&path).unwrap();
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder
        .write_header()
        .unwrap()
        .write_image_data(&png_rgb)
        .unwrap();
    eprintln!("editor screenshot: {}", path.display());

    gui.destroy(&plugin.instance.plugin_handle());
    plugin.deactivate(processor);
    // NOTE: the test's own X connection is left open: closing it destroys the parent window
    //       under the editor, and Xlib exits the process when the server goes away.
    let _ = (display, parent);
}
