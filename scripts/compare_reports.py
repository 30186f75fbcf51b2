#!/usr/bin/python3
"""Compares two directories of ship_sim reports (--report_json files, matched by name).

Usage: scripts/compare_reports.py BEFORE_DIR AFTER_DIR

Every number must agree to 1e-9 relative and every string exactly; the timing entries
(step_time_us*, wall_time_s) are skipped. Exit status 0 when they agree, 1 otherwise.
This is the check that a change meant to leave behaviour alone (a refactoring) did.
"""
import glob
import json
import os
import sys
a,b=sys.argv[1],sys.argv[2]; bad=0; n=0; worst=0.0
def walk(x,y,path):
    global bad,worst
    if isinstance(x,dict):
        for k in x:
            if k.startswith('step_time') or k=='wall_time_s' or k=='rtt_us': continue
            walk(x[k],y.get(k) if isinstance(y,dict) else None,path+'.'+k)
    elif isinstance(x,(int,float)) and not isinstance(x,bool):
        if not isinstance(y,(int,float)): bad+=1; print('missing',path); return
        r=abs(x-y)/max(abs(x),1e-300) if x!=y else 0.0
        worst=max(worst,r)
        if r>1e-9: bad+=1; print('DIFF',path,x,y)
    elif x!=y: bad+=1; print('DIFF',path,x,y)
for f in sorted(glob.glob(a+'/*.json')):
    n+=1; walk(json.load(open(f)),json.load(open(os.path.join(b,os.path.basename(f)))),os.path.basename(f))
print(f'{n} reports, {bad} differences beyond 1e-9 relative, worst relative difference {worst:.3g}')
sys.exit(1 if bad or n == 0 else 0)
