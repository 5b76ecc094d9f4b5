//! Host test: opens the editor in an X11 window under Xvfb, as a host embeds it, while the
//! plugin processes notes, and saves a screenshot to `target/host-tests/editor.png`.
//!
//! Its own test binary, because it sets `DISPLAY` for the process. Skipped with a message where
//! Xvfb is not installed, on non-Linux systems, or with `PIANIST_GUI_TEST=0`; it needs no
//! project data.

mod host_support;

#[cfg(target_os = "linux")]
#[test]
fn editor_opens_under_xvfb_and_draws_the_skeleton() {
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
        eprintln!("skipping the editor test: Xvfb is not installed (apt-get install xvfb)");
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
    let mut png_rgb = Vec::new();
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
        // SAFETY: the image comes from the live display and is freed after copying.
        let colors = unsafe {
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
            png_rgb.clear();
            let mut distinct = std::collections::HashSet::new();
            for y in 0..img.height {
                for x_ in 0..img.width {
                    let offset = (y * img.bytes_per_line + x_ * 4) as usize;
                    let p = std::slice::from_raw_parts(img.data.add(offset) as *const u8, 4);
                    png_rgb.extend([p[2], p[1], p[0]]);
                    if (x_ + y) % 7 == 0 {
                        distinct.insert((p[2], p[1], p[0]));
                    }
                }
            }
            (x.XDestroyImage)(image);
            distinct.len()
        };
        // A drawn editor has many colors (text, skeleton, notes); a black window has one.
        if colors > 20 {
            break;
        }
        assert!(start.elapsed() < DEADLINE, "the editor never drew anything");
    }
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
