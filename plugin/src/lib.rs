//! Skeleton Pianist as a CLAP and VST3 MIDI effect.
//!
//! Insert it on a MIDI track: every note, CC and pitch-bend event passes through unchanged (and
//! a stereo pair of audio, so hosts that refuse MIDI-only plugins load it), while the audio
//! thread turns notes and the host transport into one record per 30 fps video frame. A worker
//! thread runs `core`'s streaming engine on them and feeds the editor, OSC and the arrangement
//! recording.
//!
//! - [`clock`]: frame records from events and transport (audio thread, no framework types);
//! - [`bridge`]: the lock-free queue from the audio thread to the worker;
//! - [`worker`]: the engine, outputs and recording (worker thread);
//! - [`latency`]: the latency the host is told, restart requests, the skeleton's hold;
//! - [`params`], [`editor`], [`osc`], [`recording`], [`score`], [`delay`].

use std::num::NonZeroU32;
use std::sync::Arc;

use nice_plug::prelude::*;
use nice_plug_egui::{create_egui_editor, EguiEditor, EguiNiceSettings};

pub mod bridge;
pub mod clock;
pub mod delay;
pub mod editor;
pub mod latency;
pub mod osc;
pub mod outputs;
pub mod params;
pub mod pose_source;
pub mod recording;
pub mod score;
pub mod shared;
pub mod worker;

use bridge::{frame_channel, FrameSender, FRAME_QUEUE_CAPACITY};
use clock::{FrameClock, TransportSnapshot};
use delay::PassThroughDelay;
use latency::LatencyTracker;
use params::PianistParams;
use shared::Shared;
use worker::WorkerHandle;

/// What the audio thread owns between activation and deactivation (all allocated in
/// `activate`).
struct AudioState {
    /// Frame records from events and transport.
    clock: FrameClock,
    /// Our end of the queue to the worker.
    sender: FrameSender,
    /// Pass-through delay of live mode with delay compensation: as long as the latency
    /// reported at activation, whatever the parameters do until the host restarts the plugin.
    delay: PassThroughDelay,
    /// The reported latency and the restart asked for when the parameters want another.
    latency: LatencyTracker,
}

/// The plugin.
pub struct SkeletonPianist {
    /// Parameters and persisted settings.
    params: Arc<PianistParams>,
    /// State shared by the worker and the editor.
    shared: Arc<Shared>,
    /// Audio-thread state; `None` while inactive.
    audio: Option<AudioState>,
    /// The worker; `None` while inactive.
    worker: Option<WorkerHandle>,
}

impl Default for SkeletonPianist {
    fn default() -> Self {
        SkeletonPianist {
            params: Arc::new(PianistParams::default()),
            shared: Shared::new(),
            audio: None,
            worker: None,
        }
    }
}

/// Strike velocity 1..=127 of a normalized note-on velocity.
fn velocity_u7(velocity: f32) -> u8 {
    if velocity.is_finite() {
        (velocity * 127.0).round().clamp(1.0, 127.0) as u8
    } else {
        64
    }
}

/// The host transport as the clock sees it.
fn snapshot(transport: &Transport) -> TransportSnapshot {
    TransportSnapshot {
        playing: transport.playing,
        tempo_bpm: transport.tempo,
        time_signature: transport
            .time_sig_numerator
            .zip(transport.time_sig_denominator),
        position_samples: transport.pos_samples(),
        position_beats: transport.pos_beats(),
        bar_start_beats: transport.bar_start_pos_beats(),
        loop_range_samples: transport.loop_range_samples(),
    }
}

impl Plugin for SkeletonPianist {
    const NAME: &'static str = "Skeleton Pianist";
    const VENDOR: &'static str = "Skeleton Pianist";
    const URL: &'static str = "https://example.invalid/skeleton-pianist";
    const EMAIL: &'static str = "skeleton-pianist@example.invalid";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");

    // NOTE: an audio pair although the plugin only needs MIDI: Ableton Live refuses VST3
    //       plugins without audio ports.
    const AUDIO_IO_LAYOUTS: &'static [AudioIOLayout] = &[AudioIOLayout {
        main_input_channels: NonZeroU32::new(2),
        main_output_channels: NonZeroU32::new(2),
        ..AudioIOLayout::const_default()
    }];

    const MIDI_INPUT: MidiConfig = MidiConfig::MidiCCs;
    const MIDI_OUTPUT: MidiConfig = MidiConfig::MidiCCs;
    const SAMPLE_ACCURATE_AUTOMATION: bool = false;
    const INPUT_EVENT_CAPACITY: usize = 4096;

    type Editor = EguiEditor<editor::PianistEditor>;
    type SysExMessage = ();
    type BackgroundTask = ();

    fn params(&self) -> Arc<dyn Params> {
        self.params.clone()
    }

    fn editor(&mut self, _async_executor: AsyncExecutor<Self>) -> Option<Self::Editor> {
        create_egui_editor(
            self.shared.editor_state.clone(),
            self.shared.repaint.clone(),
            EguiNiceSettings::new().with_tile("Skeleton Pianist"),
            editor::PianistEditor::new(self.params.clone(), self.shared.clone()),
        )
    }

    fn activate(
        &mut self,
        _audio_io_layout: &AudioIOLayout,
        buffer_config: &BufferConfig,
        context: &mut impl ActivateContext<Self>,
    ) -> bool {
        // Hosts may activate again without deactivating: never leave a worker behind.
        if let Some(mut worker) = self.worker.take() {
            worker.stop();
        }
        let clock = FrameClock::new(buffer_config.sample_rate);
        let rate = clock.sample_rate_hz();
        let (sender, receiver) = frame_channel(FRAME_QUEUE_CAPACITY);
        let mut delay = PassThroughDelay::new(latency::max_latency_samples(rate));
        // The one place the latency changes: hosts read it after (re)activation.
        let latency_frames = latency::wanted_latency_frames(&self.params, &self.shared);
        let latency = latency::frames_to_samples(latency_frames, rate);
        delay.set_delay(latency as usize, &mut |_| {});
        context.set_latency_samples(latency);
        let status = &self.shared.status;
        status
            .latency_samples
            .store(latency, std::sync::atomic::Ordering::Relaxed);
        status
            .wanted_latency_samples
            .store(latency, std::sync::atomic::Ordering::Relaxed);
        match WorkerHandle::spawn(
            receiver,
            self.params.clone(),
            self.shared.clone(),
            buffer_config.sample_rate,
            latency_frames,
        ) {
            Ok(worker) => self.worker = Some(worker),
            Err(e) => {
                nice_error!("cannot start the worker thread: {e}");
                return false;
            }
        }
        self.audio = Some(AudioState {
            clock,
            sender,
            delay,
            latency: LatencyTracker::new(latency),
        });
        true
    }

    fn reset(&mut self) {
        if let Some(audio) = self.audio.as_mut() {
            audio.clock.reset();
            audio.delay.reset();
        }
    }

    fn process(
        &mut self,
        buffer: &mut Buffer,
        _aux: &mut AuxiliaryBuffers,
        context: &mut impl ProcessContext<Self>,
    ) -> ProcessStatus {
        let Some(audio) = self.audio.as_mut() else {
            return ProcessStatus::KeepAlive;
        };
        let block_len = buffer.samples();
        let AudioState {
            clock,
            sender,
            delay,
            latency,
        } = audio;

        // NOTE: an active plugin must not change its latency (CLAP allows
        //       `clap_host_latency.changed` only inside `activate`, VST3 reads the latency after
        //       `setActive(true)`): ask for a restart and keep the reported latency until then.
        let wanted =
            latency::wanted_latency_samples(&self.params, &self.shared, clock.sample_rate_hz());
        self.shared
            .status
            .wanted_latency_samples
            .store(wanted, std::sync::atomic::Ordering::Relaxed);
        if latency.should_request_restart(wanted) {
            context.request_restart();
        }

        clock.begin_block(&snapshot(context.transport()));
        let mut send = |record| {
            sender.send(record);
        };
        while let Some(event) = context.next_event() {
            clock.advance_to(event.timing(), &mut send);
            match event {
                NoteEvent::NoteOn { key, velocity, .. } => {
                    if let Some(key) = key.number() {
                        clock.note_on(key, velocity_u7(velocity));
                    }
                }
                NoteEvent::NoteOff { key, .. } | NoteEvent::Choke { key, .. } => {
                    if let Some(key) = key.number() {
                        clock.note_off(key);
                    }
                }
                NoteEvent::MidiCC {
                    cc: control_change::DAMPER_PEDAL,
                    value,
                    ..
                } => {
                    clock.sustain(value >= 0.5);
                }
                _ => {}
            }
            if let Some(event) = delay.push_event(event) {
                let _ = context.try_send_event(event);
            }
        }
        delay.pop_due(block_len, &mut |event| {
            let _ = context.try_send_event(event);
        });
        clock.end_block(block_len as u32, &mut send);
        delay.process_audio(buffer.as_slice(), block_len);

        // Keep processing through silence: the skeleton moves while nothing sounds.
        ProcessStatus::KeepAlive
    }

    fn deactivate(&mut self) {
        if let Some(mut worker) = self.worker.take() {
            worker.stop();
        }
        self.audio = None;
    }
}

impl ClapPlugin for SkeletonPianist {
    const CLAP_ID: &'static str = "invalid.example.skeleton-pianist";
    const CLAP_DESCRIPTION: Option<&'static str> =
        Some("A pianist's skeleton that plays along with the MIDI it passes through");
    const CLAP_MANUAL_URL: Option<&'static str> = Some(Self::URL);
    const CLAP_SUPPORT_URL: Option<&'static str> = None;
    const CLAP_FEATURES: &'static [ClapFeature] = &[
        ClapFeature::NoteEffect,
        ClapFeature::Analyzer,
        ClapFeature::Utility,
        ClapFeature::Stereo,
    ];
}

impl Vst3Plugin for SkeletonPianist {
    const VST3_CLASS_ID: [u8; 16] = *b"SkeletonPianist1";
    // "Instrument" first so hosts offer it on instrument/MIDI tracks, where MIDI reaches it.
    const VST3_SUBCATEGORIES: &'static [Vst3SubCategory] = &[
        Vst3SubCategory::Instrument,
        Vst3SubCategory::Tools,
        Vst3SubCategory::Analyzer,
    ];
}

nice_export_clap!(SkeletonPianist);
nice_export_vst3!(SkeletonPianist);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn velocity_maps_to_midi_range() {
        assert_eq!(velocity_u7(100.0 / 127.0), 100);
        assert_eq!(velocity_u7(0.0), 1);
        assert_eq!(velocity_u7(f32::NAN), 64);
    }
}
