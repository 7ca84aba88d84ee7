"""How many grams can flow while a jaw is silent, and how well the current flow extrapolates them:
the table in docs/control.md ("Why the jaw timeout is 0.4 s"). Plain python3, no packages.

python3 docs/tools/flow_unseen.py [../shared/data/robocap-pours-2023]
"""
import csv, glob, sys
root = (sys.argv[1] if len(sys.argv) > 1 else '../shared/data/robocap-pours-2023') + '/trials'
for T in [0.1,0.2,0.3,0.4,0.5]:
    n=int(round(T*100)); errs=[]; unseen=[]
    for d in sorted(glob.glob(root+'/*')):
        w=list(csv.reader(open(d+'/weight.csv')))[1:]
        g=[float(r[1]) for r in w]
        for i in range(10,len(g)-n):
            flow=(g[i]-g[i-10])/0.1
            if flow<5: continue  # only while pouring
            errs.append(abs(g[i+n]-g[i]-flow*T)); unseen.append(g[i+n]-g[i])
    errs.sort(); unseen.sort()
    q=lambda a,p:a[min(len(a)-1,int(p*len(a)))]
    print(f"T={T}: unseen max {max(unseen):.1f} g; extrapolation error p50 {q(errs,.5):.2f} p99 {q(errs,.99):.2f} max {max(errs):.2f} g")
