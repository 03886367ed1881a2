"""Sample the summed RSS of a process and all its descendants every 0.5 s; print the peak (kB) at exit."""
import os, sys, time
root = int(sys.argv[1]); out = sys.argv[2]; peak = 0
def tree():
    kids = {}
    for d in os.listdir('/proc'):
        if d.isdigit():
            try:
                with open(f'/proc/{d}/stat') as f: parts = f.read().rsplit(')', 1)[1].split()
                kids.setdefault(int(parts[1]), []).append(int(d))
            except OSError: pass
    todo, seen = [root], []
    while todo:
        p = todo.pop(); seen.append(p); todo += kids.get(p, [])
    return seen
while os.path.exists(f'/proc/{root}'):
    total = 0
    for p in tree():
        try:
            with open(f'/proc/{p}/status') as f:
                for line in f:
                    if line.startswith('VmRSS:'): total += int(line.split()[1])
        except OSError: pass
    if total > peak:
        peak = total
        with open(out, 'w') as f: f.write(f"{peak}\n")
    time.sleep(0.5)
