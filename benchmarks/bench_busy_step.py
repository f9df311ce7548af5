"""Step time idle and with N busy processes, rotenv's thread policy on (default) or off (ROTENV_NOPOLICY=1)."""
import time, os, sys, contextlib, multiprocessing as mp
import numpy as np
def spin(stop):
    while not stop.is_set(): pass
def steps(env, n=12):
    ts=[]
    for k in range(n):
        a=np.radians([(-1)**k*10.0, 5.0, 0.0]); t0=time.perf_counter(); env.step(a); ts.append(time.perf_counter()-t0)
    return 1e3*np.median(ts)
if __name__=="__main__":
    import gymnasium as gym, rotenv
    from rotenv import threads
    if os.environ.get("ROTENV_NOPOLICY"):
        threads.limit = contextlib.nullcontext
    env=gym.make("rotenv/FrankaWristRotation-v0").unwrapped; env.reset(seed=0); steps(env,3)
    idle=steps(env)
    stop=mp.Event(); ps=[mp.Process(target=spin,args=(stop,)) for _ in range(os.cpu_count())]; [p.start() for p in ps]; time.sleep(0.5)
    busy=[steps(env) for _ in range(3)]
    stop.set(); [p.join() for p in ps]
    print(f"policy={'off' if os.environ.get('ROTENV_NOPOLICY') else 'on'} idle {idle:.1f} ms, busy {', '.join(f'{b:.1f}' for b in busy)} ms -> {', '.join(f'{b/idle:.2f}x' for b in busy)}")
