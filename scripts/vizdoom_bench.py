# Frames per second of ViZDoom's defend_the_center as issue 12 states the baseline: 160x120 GRAY8, one
# tic per action, get_state() every step, random actions, new episodes included, one core. Prints one
# JSON line like `hive env bench`.
import json, os, random, sys, time
import vizdoom as vzd
seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
game = vzd.DoomGame()
game.load_config(os.path.join(vzd.scenarios_path, "defend_the_center.cfg"))
game.set_screen_resolution(vzd.ScreenResolution.RES_160X120)
game.set_screen_format(vzd.ScreenFormat.GRAY8)
game.set_window_visible(False)
game.set_sound_enabled(False)
game.set_seed(1)
game.init()
n = game.get_available_buttons_size()
actions = [[i == j for j in range(n)] for i in range(n)]
rng = random.Random(0)
frames, t0 = 0, time.perf_counter()
game.new_episode()
while True:
    for _ in range(500):
        if game.is_episode_finished():
            game.new_episode()
        state = game.get_state()
        _ = state.screen_buffer
        game.make_action(rng.choice(actions), 1)
        frames += 1
    el = time.perf_counter() - t0
    if el >= seconds:
        break
print(json.dumps({"env": "vizdoom defend_the_center 160x120 GRAY8", "steps_per_s": frames / el, "frames_per_s": frames / el}))
