ardour {
	["type"]    = "dsp",
	name        = "Skeleton Smoke Notes",
	category    = "Utility",
	license     = "MIT",
	author      = "Skeleton Pianist tests",
	description = [[Test helper for tests/tests/daw_ardour.rs: passes MIDI through and, while the transport rolls, plays a two-hand arpeggio (one note every 1/8 s, 0.1 s long, both hands).]]
}

function dsp_ioconfig ()
	return { { midi_in = 1, midi_out = 1, audio_in = 0, audio_out = 0 }, }
end

local rate = 48000
local pos = 0        -- samples rolled so far
local step = 6000    -- samples between note starts (1/8 s at 48 kHz)
local len = 4800     -- note length
local k = 0          -- next note number in the pattern
local held = {}      -- { off_at, note } pending note-offs
local right = { 60, 64, 67, 72, 76, 79, 84, 79, 76, 72, 67, 64 }
local left  = { 36, 43, 48, 43 }

function dsp_init (sr)
	rate = sr
	step = math.floor (sr / 8)
	len = math.floor (sr / 10)
end

function dsp_run (_, _, n_samples)
	local cnt = 1
	local function tx (t, d)
		midiout[cnt] = { time = t, data = d }
		cnt = cnt + 1
	end
	for _, b in pairs (midiin) do
		tx (b["time"], b["data"])
	end
	if not Session:transport_rolling () then
		return
	end
	for s = 0, n_samples - 1 do
		local now = pos + s
		for i = #held, 1, -1 do
			if held[i][1] == now then
				tx (s + 1, { 0x80, held[i][2], 0 })
				table.remove (held, i)
			end
		end
		if now % step == 0 then
			local r = right[(k % #right) + 1]
			tx (s + 1, { 0x90, r, 70 + (k % 4) * 10 })
			held[#held + 1] = { now + len, r }
			if k % 4 == 0 then
				local l = left[((k // 4) % #left) + 1]
				tx (s + 1, { 0x90, l, 80 })
				held[#held + 1] = { now + 2 * len, l }
			end
			k = k + 1
		end
	end
	pos = pos + n_samples
end
